"""``bag``: inspect and mend bags from the shell (``bag info``, ``bag repair``, ``bag reindex``).

Pure Python (no rclpy). Errors print one line naming the file and exit with status 2.
"""
import argparse
import sys

from uav_bag.errors import BagError
from uav_bag.reader import bag_info, BagInfo
from uav_bag.repair import reindex, repair


def format_info(info: BagInfo) -> str:
    """Human-readable summary, in the spirit of ``ros2 bag info``."""
    lines = [
        f'Files:             {", ".join(info.files)}',
        f'Bag size:          {info.size_bytes / 1e6:.3f} MB',
        f'Complete:          {"yes" if info.complete else "NO (unfinished; run bag repair)"}',
        f'Compression:       {info.compression or "-"}',
        f'Duration:          {info.duration_s:.3f} s',
        f'Start:             {info.start_ns} ns',
        f'End:               {info.end_ns} ns',
        f'Messages:          {info.message_count}',
        'Topic information:',
    ]
    width = max((len(n) for n in info.topics), default=0)
    for t in info.topics.values():
        lines.append(f'  {t.name:<{width}}  {t.type:<34} {t.message_count:>9} msgs')
    run = info.metadata.get('uav_run')
    if run:
        lines.append('Run:')
        for key in ('run_name', 'git_revision', 'started', 'hostname'):
            if key in run:
                lines.append(f'  {key}: {run[key]}')
    for problem in info.problems:
        lines.append(f'Problem: {problem}')
    return '\n'.join(lines)


def main(argv=None) -> int:
    """Entry point of ``bag``."""
    parser = argparse.ArgumentParser(prog='bag', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    p_info = sub.add_parser('info', help='summary of a bag file or directory')
    p_info.add_argument('path')
    p_rep = sub.add_parser('repair', help='write a finished copy of a file cut short')
    p_rep.add_argument('path', help='the .mcap file')
    p_rep.add_argument('-o', '--output', help='output file (default <stem>.repaired.mcap)')
    p_rep.add_argument('--in-place', action='store_true',
                       help='replace the file (original kept as .bak) and rewrite metadata.yaml')
    p_re = sub.add_parser('reindex', help="rewrite a bag directory's metadata.yaml")
    p_re.add_argument('path', help='the bag directory')
    args = parser.parse_args(argv)
    try:
        if args.command == 'info':
            sys.stdout.write(format_info(bag_info(args.path)) + '\n')
        elif args.command == 'repair':
            rep = repair(args.path, args.output, in_place=args.in_place)
            sys.stdout.write(
                f'repaired {rep.source} -> {rep.output}: {rep.messages} messages in '
                f'{rep.chunks} chunks recovered, {rep.lost_bytes} trailing bytes dropped'
                + (f' ({rep.problem})' if rep.problem else '')
                + (f'; original kept as {rep.backup}' if rep.backup else '') + '\n')
        else:
            sys.stdout.write(f'wrote {reindex(args.path)}\n')
    except (BagError, ValueError, OSError) as exc:
        sys.stderr.write(f'bag {args.command}: error: {exc}\n')
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
