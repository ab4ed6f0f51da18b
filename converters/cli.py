"""``convertkit``: dataset conversion and synthetic dataset replicas.

Each subcommand lives in its own module that exposes ``register(subparsers)``; the parser it adds carries the
handler as ``func`` (called with the parsed arguments).
"""
from __future__ import annotations

from collections.abc import Sequence

from calibkit.cli_support import ArgumentParser, run_cli
from converters import check, convert_cli, infos, merge_cli, render
from converters.synth import cli as synth_cli

SUBCOMMANDS = (synth_cli, convert_cli, merge_cli, check, infos, render)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="convertkit", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for module in SUBCOMMANDS:
        module.register(subparsers)
    return parser


def _main(argv: Sequence[str] | None) -> int | None:
    args = build_parser().parse_args(argv)
    return args.func(args)


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli("convertkit", _main, argv)


if __name__ == "__main__":
    raise SystemExit(main())
