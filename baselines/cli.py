"""The `odv-ilc` command line (also `python -m baselines`).

Subcommands print a human summary, or with `--json` one JSON document on stdout; progress and
logs go to stderr. Files are written atomically under `--out`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

Handler = Callable[[argparse.Namespace], int]


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _emit(args: argparse.Namespace, document: dict, summary: str) -> None:
    if args.json:
        print(json.dumps(document))
    else:
        print(summary)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from . import reproduce

    _log(f"reproduce: Z-path, paper settings, {args.iterations} iterations; long run {args.long_iterations} "
         f"iterations (seed {args.seed})")
    result = reproduce.reproduce(seed=args.seed, iterations=args.iterations, long_iterations=args.long_iterations)
    document = reproduce.write_outputs(result, Path(args.out))
    _log(f"reproduce: wrote {args.out}/reproduce.json, reproduce.md and {len(document['figures'])} figures")
    _emit(args, document, reproduce.markdown_table(document) + "\n" + reproduce.long_run_table(document))
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="odv-ilc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="the paper's Table 1 and figures on the default vehicle")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (pass i uses (seed, i))")
    p.add_argument("--iterations", type=_positive_int, default=5, help="ILC iterations after the first run")
    p.add_argument("--long-iterations", type=_positive_int, default=50, help="iterations of the long run")
    p.add_argument("--out", default="results/reproduce", help="folder for the JSON, Markdown and figures")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(handler=cmd_reproduce)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    return handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
