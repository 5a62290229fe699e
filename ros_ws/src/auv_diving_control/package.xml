<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_diving_control</name>
  <!-- Keep in step with /pyproject.toml [project] version (tests/test_ros_ws_package.py). -->
  <version>0.1.0</version>
  <description>ROS 2 (Jazzy) simulation and depth control of a REMUS-class AUV in the diving plane</description>
  <maintainer email="maintainers@example.com">AUV diving control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Runtime dependencies: every one in /pyproject.toml [project] dependencies is here, as an
       exec_depend or in the pip list below (tests/test_ros_ws_package.py checks both). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- The RMW the suite is tuned for: launching.py gives every node config/fastdds_localhost.xml
       (Fast DDS discovery announcements); rclpy's PyPI wheel names no RMW (only as an extra). -->
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Installed with pip (requirements.lock pins them), not with rosdep: ros/rosdistro's
       rosdep/python.yaml has no key for them (no python3-mcap, python3-mcap-pip,
       python3-zstandard or python3-lz4 entry, checked at ros/rosdistro 8468e88, 2026-08-22), and
       an exec_depend on an unknown key makes `rosdep install` fail for the whole package.
       casadi (auv_model/min_time.py; its wheel bundles IPOPT) is pip-installed too: rosdistro's
       key casadi-pip (ros/rosdistro 000730d) would install whatever version is newest, not the
       pinned one. osqp (auv_controller_node/laws/mpc.py) likewise: rosdistro's python3-osqp is
       not on every platform and would not be the pinned version. pyarrow (the Monte Carlo
       campaigns' Parquet files) and distributed (their Dask scheduler, auv_tools/montecarlo)
       are pinned with pip for the same reason.
       pip: mcap zstandard lz4 casadi osqp pyarrow distributed -->

  <test_depend>python3-pytest</test_depend>
  <!-- Optional linters: only used when installed (ament_flake8, ament_pep257). -->
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
