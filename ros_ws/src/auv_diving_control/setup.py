"""ament_python package definition of auv_diving_control for colcon.

The Python packages and config/ next to this file are relative symlinks to the top-level
directories of the repository, so there is one copy of the code. The version and the console
scripts must match /pyproject.toml (tests/test_ros_ws_package.py checks both). config/ (params
files, vehicle profiles) and launch/ (if present) are installed to share/auv_diving_control/;
the console scripts to lib/auv_diving_control/ (setup.cfg), where `ros2 run` starts them.
"""

import os

from setuptools import find_packages, setup

package_name = 'auv_diving_control'
python_packages = ['auv_model', 'auv_ros', 'auv_sim_node', 'auv_observer_node',
                   'auv_controller_node', 'auv_tools', 'auv_bag']
here = os.path.dirname(os.path.abspath(__file__))


def share_data_files(root):
    """(share/<pkg>/<dir>, [files]) for every file under `root` (config/, launch/) next to this
    file, subfolders included; nothing when `root` does not exist."""
    entries = []
    for directory, subdirs, files in os.walk(os.path.join(here, root), followlinks=True):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith(('.', '__')))
        relative = os.path.relpath(directory, here)
        paths = sorted(os.path.join(relative, f) for f in files if not f.startswith('.'))
        if paths:
            entries.append((os.path.join('share', package_name, relative), paths))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(
        where=here,
        include=[p for name in python_packages for p in (name, name + '.*')]),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + share_data_files('config') + share_data_files('launch'),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='AUV diving control maintainers',
    maintainer_email='maintainers@example.com',
    description='ROS 2 (Jazzy) simulation and depth control of a REMUS-class AUV in the '
                'diving plane',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'auv_sim_node = auv_sim_node:main',
            'auv_observer_node = auv_observer_node:main',
            'auv_controller_node = auv_controller_node:main',
            'auv_demo = auv_tools:demo_main',
            'auv_bag = auv_bag:main',
            'auv_loop = auv_tools:loop_main',
        ],
    },
)
