"""PNG plots of analysed bags (matplotlib, Agg backend): depth with its reference, each state
with its estimate, stern-plane command and applied angle; one set per bag, or overlaid."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auv_bag.analyze import Analysis  # noqa: E402

STATE_LABELS = ('depth z (m)', 'pitch theta (rad)', 'heave w (m/s)', 'pitch rate q (rad/s)')


def _label(result: Analysis) -> str:
    return result.label or f'{result.bag} ({result.controller}/{result.observer})'


def _keep_in_view(axes, results: list[Analysis], column) -> None:
    """With a diverged run among converged ones, scale the axes to the converged runs (the
    diverged curve leaves the plot, marked in its legend label)."""
    kept = [r for r in results if not r.diverged]
    if not kept or len(kept) == len(results):
        return
    values = np.concatenate([column(r) for r in kept])
    values = values[np.isfinite(values)]
    if values.size:
        low, high = float(values.min()), float(values.max())
        margin = 0.1 * (high - low or 1.0)
        axes.set_ylim(low - margin, high + margin)


def _depth(results: list[Analysis], path: Path) -> None:
    """Depth of each run; each distinct reference once, dashed."""
    figure, axes = plt.subplots(figsize=(8, 4))
    drawn: set = set()
    for result in results:
        data = result.data
        line, = axes.plot(data.truth.t, data.truth.values[:, 0], label=_label(result) + (
            ' (diverged, off scale)' if result.diverged and len(results) > 1 else ''))
        if len(data.setpoint):
            key = ('topic', len(data.setpoint), float(data.setpoint.values[-1, 0]))
            t, r = data.setpoint.t, data.setpoint.values[:, 0]
        else:
            key = ('constant', result.reference)
            constant = float(result.reference.split()[0]) if result.reference.endswith(' m') \
                else 0.0
            t, r = data.truth.t[[0, -1]], [constant, constant]
        if key not in drawn:
            drawn.add(key)
            single = len(results) == 1
            axes.plot(t, r, '--', color=line.get_color() if single else 'black',
                      label='reference' if not single or len(drawn) == 1 else None)
    _keep_in_view(axes, results, lambda r: r.data.truth.values[:, 0])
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
                          color=line.get_color(), label=f'{_label(result)} estimate')
    for axes, label in zip(grid, STATE_LABELS):
        axes.set_ylabel(label)
        axes.grid(True)
    grid[0].legend(fontsize='small')
    grid[-1].set_xlabel('t (s)')
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def _stern_plane(results: list[Analysis], path: Path) -> None:
    """Command (dotted) and applied angle of one run; the applied angles of several."""
    figure, axes = plt.subplots(figsize=(8, 4))
    for result in results:
        data = result.data
        if len(results) == 1:
            axes.plot(data.command.t, data.command.values[:, 0], ':',
                      label=f'{_label(result)} command')
        axes.plot(data.fin.t, data.fin.values[:, 0], label=f'{_label(result)} applied')
    _keep_in_view(axes, results, lambda r: r.data.fin.values[:, 0])
    axes.set_xlabel('t (s)')
    axes.set_ylabel('stern plane (rad)')
    axes.grid(True)
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


PLOTS = {'depth': _depth, 'states': _states, 'stern_plane': _stern_plane}


def write_plots(results: list[Analysis], directory: str | Path, overlay: bool = False,
                prefix: str = 'overlay', plots: tuple[str, ...] = tuple(PLOTS)) -> list[Path]:
    """Write the depth/states/stern_plane PNGs (per bag as <bag>_<plot>.png, or all bags on
    the same axes as <prefix>_<plot>.png); their paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sets = [(prefix, results)] if overlay else [(r.bag, [r]) for r in results]
    written = []
    for prefix, group in sets:
        for name, draw in ((name, PLOTS[name]) for name in plots):
            path = directory / f'{prefix}_{name}.png'
            draw(group, path)
            written.append(path)
    return written
