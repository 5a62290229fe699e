"""Campaign wall time: the thesis campaign in lockstep (goal: under 3 minutes on this 2-core
machine), and the same runs in real time for comparison.

    python benchmarks/campaign_wall_time.py [--config config/campaigns/thesis.yaml]
                                            [--jobs 2] [--realtime-jobs 4] [--no-realtime]

Each pass is `auv_bag campaign CONFIG --output-dir TMP/<pass>` from the venv's entry point, as a
user runs it (lockstep; then `--realtime`, where every run lasts its vehicle time on the wall
clock). Printed per pass: wall time, CPU time of every process it started (user + system, from
getrusage of the waited-for children), runs failed, and the mean wall time per run from its
campaign.json. Real-time runs use little CPU, so they may run more at a time than there are
cores (--realtime-jobs); their wall time is bounded below by sum(durations) / jobs.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from auv_bag.campaign_spec import load_campaign
from auv_tools.launching import entry_point, isolate_this_process
from bench_common import load_average, print_machine_info, print_table

ROOT = Path(__file__).resolve().parent.parent
GOAL_S = 180.0


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def one_pass(config: Path, output: Path, jobs: int, realtime: bool) -> dict:
    """Run the campaign once; its wall and CPU time and what its campaign.json says."""
    command = [entry_point('auv_bag'), 'campaign', str(config), '-j', str(jobs),
               '--output-dir', str(output)] + (['--realtime'] if realtime else [])
    cpu, start = children_cpu(), time.monotonic()
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    wall, cpu = time.monotonic() - start, children_cpu() - cpu
    record = json.loads((output / 'campaign.json').read_text()) \
        if (output / 'campaign.json').is_file() else {'runs': {}}
    runs = record['runs'].values()
    return {'wall': wall, 'cpu': cpu, 'exit': done.returncode, 'runs': len(runs),
            'failed': sum(1 for r in runs if r['failed']),
            'retried': sum(1 for r in runs if r.get('retried')),
            'mean_run_wall': statistics.mean(r['wall'] for r in runs) if runs else float('nan'),
            'tail': done.stderr.strip().splitlines()[-3:]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', default=str(ROOT / 'config' / 'campaigns' / 'thesis.yaml'))
    parser.add_argument('--jobs', type=int, default=2, help='lockstep runs at a time')
    parser.add_argument('--realtime-jobs', type=int, default=4,
                        help='real-time runs at a time')
    parser.add_argument('--no-realtime', action='store_true', help='skip the real-time pass')
    parser.add_argument('--keep', action='store_true', help='keep the output directories')
    args = parser.parse_args()
    isolate_this_process()
    config = Path(args.config)
    _, specs = load_campaign(config)
    vehicle_time = sum(spec.duration for spec in specs)
    print(f'campaign {config.name}: {len(specs)} runs, {vehicle_time:.0f} s of vehicle time '
          'in all')
    print_machine_info()
    work = Path(tempfile.mkdtemp(prefix='auv_bench_campaign_'))
    passes = [('lockstep', args.jobs, False)]
    if not args.no_realtime:
        passes.append(('real time', args.realtime_jobs, True))
    rows, results = [], {}
    for name, jobs, realtime in passes:
        print(f'{name}: -j {jobs} ...', flush=True)
        result = one_pass(config, work / name.replace(' ', '_'), jobs, realtime)
        results[name] = result
        rows.append([name, str(jobs), f'{result["wall"]:.1f}', f'{result["cpu"]:.0f}',
                     f'{result["cpu"] / result["wall"]:.2f}', f'{result["mean_run_wall"]:.1f}',
                     f'{result["runs"]}', f'{result["failed"]}', f'{result["retried"]}',
                     f'{vehicle_time / result["wall"]:.1f}'])
        if result['exit'] != 0:
            print('  ' + '\n  '.join(result['tail']))
    print()
    print_table(['pass', 'jobs', 'wall (s)', 'CPU (s)', 'CPU / wall', 'mean run wall (s)',
                 'runs', 'failed', 'retried', 'vehicle s per wall s'], rows)
    lockstep = results['lockstep']['wall']
    complete = all(r['exit'] == 0 and r['failed'] == 0 for r in results.values())
    print(f'\nlockstep: {lockstep:.0f} s of wall time; goal under {GOAL_S:.0f} s: '
          f'{"met" if lockstep < GOAL_S and complete else "NOT met"}'
          + ('' if complete else ' (runs failed)'))
    if 'real time' in results:
        print(f'real time / lockstep wall time: {results["real time"]["wall"] / lockstep:.2f}')
    print(f'load average at the end: {load_average()}')
    if args.keep:
        print(f'output kept in {work}')
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if complete else 1


if __name__ == '__main__':
    raise SystemExit(main())
