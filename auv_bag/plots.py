"""PNG plots of analysed bags (matplotlib, Agg backend): depth with its reference, each state
with its estimate, stern-plane command and applied angle; one set per bag, or overlaid."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from auv_bag.analyze import Analysis  # noqa: E402

STATE_LABELS = ('depth z (m)', 'pitch theta (rad)', 'heave w (m/s)', 'pitch rate q (rad/s)')


def _label(result: Analysis) -> str:
    return f'{result.bag} ({result.controller}/{result.observer})'


def _depth(results: list[Analysis], path: Path) -> None:
    figure, axes = plt.subplots(figsize=(8, 4))
    for result in results:
        data = result.data
        line, = axes.plot(data.truth.t, data.truth.values[:, 0], label=_label(result))
        if len(data.setpoint):
            axes.plot(data.setpoint.t, data.setpoint.values[:, 0], '--', color=line.get_color(),
                      label=f'{result.bag} reference')
        else:
            axes.axhline(float(result.reference.split()[0]) if result.reference.endswith(' m')
                         else 0.0, linestyle='--', color=line.get_color(),
                         label=f'{result.bag} reference')
    axes.set_xlabel('t (s)')
    axes.set_ylabel('depth (m, down)')
    axes.invert_yaxis()
    axes.grid(True)
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def _states(results: list[Analysis], path: Path) -> None:
    figure, grid = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for result in results:
        data = result.data
        for i, axes in enumerate(grid):
            line, = axes.plot(data.truth.t, data.truth.values[:, i], label=f'{_label(result)}')
            if len(data.estimate):
                axes.plot(data.estimate.t, data.estimate.values[:, i], ':',
                          color=line.get_color(), label=f'{result.bag} estimate')
    for axes, label in zip(grid, STATE_LABELS):
        axes.set_ylabel(label)
        axes.grid(True)
    grid[0].legend(fontsize='small')
    grid[-1].set_xlabel('t (s)')
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def _stern_plane(results: list[Analysis], path: Path) -> None:
    figure, axes = plt.subplots(figsize=(8, 4))
    for result in results:
        data = result.data
        line, = axes.plot(data.command.t, data.command.values[:, 0], ':',
                          label=f'{_label(result)} command')
        axes.plot(data.fin.t, data.fin.values[:, 0], color=line.get_color(),
                  label=f'{result.bag} applied')
    axes.set_xlabel('t (s)')
    axes.set_ylabel('stern plane (rad)')
    axes.grid(True)
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def write_plots(results: list[Analysis], directory: str | Path,
                overlay: bool = False) -> list[Path]:
    """Write depth/states/stern_plane PNGs (per bag, or `overlay_*` for all); their paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sets = [('overlay', results)] if overlay else [(r.bag, [r]) for r in results]
    written = []
    for prefix, group in sets:
        for name, draw in (('depth', _depth), ('states', _states),
                           ('stern_plane', _stern_plane)):
            path = directory / f'{prefix}_{name}.png'
            draw(group, path)
            written.append(path)
    return written
