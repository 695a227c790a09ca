"""``rocksupport`` command line: a thin dispatcher over per-command modules.

Each command lives in its own module exposing ``configure(parser)`` (cheap: no heavy
imports) and ``main(args) -> int``. The top-level ``--help`` imports none of them.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from compute.errors import Cancelled, InputError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("compute.pipeline_cli", "run the pipeline on a scan and write results into a folder"),
    "simulate": ("compute.synthetic.cli", "generate a synthetic ray-cast mine drive with ground truth"),
    "score": ("compute.score", "score a result folder against simulator ground truth"),
    "train-bolts": ("compute.bolts.train", "train the bolt segmenter on simulated scans"),
    "serve": ("compute.service.server", "run the gRPC compute service"),
    "submit": ("compute.service.client", "upload a scan to a server, run it and download the results"),
    "view": ("viewer.cli", "open the web viewer on a result, a stage or a server job"),
    "bench": ("compute.bench", "benchmark the pipeline stages against plain library calls"),
}


def build_parser(load: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the sub-command ``load`` (if given) has its module imported."""
    p = argparse.ArgumentParser(prog="rocksupport", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        if name == load:
            m = importlib.import_module(mod)
            m.configure(sp)
            sp.set_defaults(_main=m.main)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cmd = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(cmd if cmd in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_main", None):
        parser.print_help()
        return 0 if not argv or "-h" in argv or "--help" in argv else 2
    try:
        return int(args._main(args) or 0)
    except InputError as e:
        print(f"rocksupport {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Cancelled as e:
        print(f"rocksupport {args.command}: cancelled: {e}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"rocksupport {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
