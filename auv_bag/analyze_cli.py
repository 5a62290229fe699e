"""The `auv_bag analyze` subcommand: the table of `auv_bag.analyze` on stdout, and the CSV,
Markdown and plots the options ask for. A bag with no loop data (fewer than 2 ground_truth
samples: nothing to measure) is refused: one line, exit 2 as every input auv_bag cannot use
(a table of n/a with exit 0 read as a successful analysis), and no file is written."""

from __future__ import annotations

from pathlib import Path

from auv_bag.analyze import analyze, markdown_report, status, text_table, write_csv
from auv_bag.bagfile import BagError


def add_parser(verbs) -> None:
    """The `analyze` subcommand of auv_bag."""
    parser = verbs.add_parser('analyze', help='metrics, laws in force and plots of bags')
    parser.add_argument('bags', nargs='+', metavar='BAG')
    parser.add_argument('--csv', metavar='OUT.csv', help='write the rows as CSV')
    parser.add_argument('--markdown', metavar='OUT.md', help='write a Markdown report')
    parser.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    parser.add_argument('--overlay', action='store_true',
                        help='draw every bag on the same axes (with --plots)')
    parser.set_defaults(run=run)


def run(options) -> int:
    """`auv_bag analyze`: the table on stdout, then the requested files."""
    results = [analyze(bag) for bag in options.bags]
    empty = [bag for bag, result in zip(options.bags, results) if status(result) == 'NO DATA']
    if empty:
        raise BagError(f'no loop data (fewer than 2 ground_truth samples) in {", ".join(empty)}'
                       '; analyze needs a recorded run of the loop')
    print(text_table(results))
    if options.csv:
        write_csv(results, options.csv)
    if options.markdown:
        Path(options.markdown).write_text(markdown_report(results))
    if options.plots:
        from auv_bag.plots import write_plots     # matplotlib only when plotting
        for path in write_plots(results, options.plots, options.overlay):
            print(f'wrote {path}')
    return 0
