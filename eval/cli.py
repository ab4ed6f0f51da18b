"""``evalkit``: evaluate a submission, rank many, or print a preset's configuration.

    evalkit evaluate --gt GT --pred PRED.json --preset NAME [--config CFG.json] [--split NAME] [--sectors 4]
                     [--range-bands 0,20,40,inf] [--class-rule all|with_gt] [--out DIR]
    evalkit leaderboard --gt GT --preset NAME SUBMISSION... --out DIR [--names A,B,...] [--sectors 4]
                        [--layout paper-kitti360|paper-cross-dataset|paper-polar-ablation|paper-fusion-ablation|
                                  paper-sectors]
    evalkit preset NAME

GT is a ground-truth JSON file or a nuScenes store directory (with ``--split``).  Bad input: one line on stderr, exit 2.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path

from calibkit.cli_support import ArgumentParser, atomic_write_text, run_cli

from eval.api import evaluate, load_ground_truth, resolve_config
from eval.errors import EvalInputError
from eval.ingest import check_coverage, read_submission
from eval.paper_tables import LAYOUTS
from eval.presets import PRESET_NAMES
from eval.report import dumps, format_summary, write_evaluation
from eval.subsets import RangeBands, Sectors

PROG = "evalkit"


MAX_SECTORS = 360  # one-degree sectors


def _sectors(count: int) -> Sectors | None:
    if not 0 <= count <= MAX_SECTORS:
        raise EvalInputError(f"--sectors must be between 0 and {MAX_SECTORS}, got {count}")
    return Sectors.uniform(count) if count else None


def _bands(text: str | None) -> RangeBands | None:
    if not text:
        return None
    try:
        bounds = tuple(math.inf if part.strip() == "inf" else float(part) for part in text.split(","))
        return RangeBands(bounds)
    except ValueError as error:
        raise EvalInputError(f"--range-bands: {error} (expected increasing bounds such as 0,20,40,inf)") from None


def _add_common(parser: ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, help="ground-truth JSON or nuScenes store directory")
    parser.add_argument("--split", help="split name in <version>/splits.json (store GT only)")
    parser.add_argument("--preset", default="nuscenes", choices=PRESET_NAMES)
    parser.add_argument("--config", help="JSON overriding the preset (devkit config format plus tp_metrics, ...)")
    parser.add_argument("--sectors", type=int, default=4, help="number of angular sectors (0 = none)")
    parser.add_argument("--class-rule", default="all", choices=("all", "with_gt"),
                        help="classes in subset means: all (devkit) or only those with GT in the subset")


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description="nuScenes-devkit-identical detection evaluation")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    run = commands.add_parser("evaluate", help="evaluate one submission")
    _add_common(run)
    run.add_argument("--pred", required=True, help="nuScenes results submission JSON")
    run.add_argument("--range-bands", help="comma-separated ego-distance bounds in metres, e.g. 0,20,40,inf")
    run.add_argument("--out", help="folder for metrics_summary.json and metrics_details.json")
    run.add_argument("--allow-negative-scores", action="store_true",
                     help="accept negative scores as the devkit does (refused where the devkit would abort)")
    board = commands.add_parser("leaderboard", help="rank several submissions")
    _add_common(board)
    board.add_argument("submissions", nargs="+", help="submission JSON files")
    board.add_argument("--names", help="comma-separated method names (default: file stems)")
    board.add_argument("--out", required=True, help="folder for tables and plots")
    board.add_argument("--cache", help="cache folder for per-submission results (default: OUT/.cache)")
    board.add_argument("--layout", choices=LAYOUTS, help="write OUT/LAYOUT.md/.csv/.html in the layout of one of the "
                       "paper's tables instead of the ranked tables and plots (rows by method name: fusionkit config "
                       "names get the paper's labels)")
    show = commands.add_parser("preset", help="print a preset's configuration as JSON")
    show.add_argument("name", choices=PRESET_NAMES)
    return parser


def _evaluate(args) -> int:
    config = resolve_config(args.preset, args.config)
    gt = load_ground_truth(args.gt, config, args.split)
    boxes, meta = read_submission(args.pred, config, args.allow_negative_scores)
    check_coverage(gt.sample_tokens, boxes.sample_tokens, args.pred)
    result = evaluate(gt, boxes, config=config, sectors=_sectors(args.sectors), range_bands=_bands(args.range_bands),
                      class_rule=args.class_rule, allow_negative_scores=args.allow_negative_scores)
    print(format_summary(result))
    if args.out:
        write_evaluation(result, args.out, meta)
        print(f"wrote {Path(args.out) / 'metrics_summary.json'} and metrics_details.json")
    return 0


def _leaderboard(args) -> int:
    from eval.leaderboard import evaluate_submissions

    config = resolve_config(args.preset, args.config)
    names = [n.strip() for n in args.names.split(",")] if args.names is not None else None
    if names is not None and len(names) != len(args.submissions):
        raise EvalInputError(f"--names lists {len(names)} names for {len(args.submissions)} submissions")
    for k, name in enumerate(names or []):
        if not name or name in names[:k]:
            raise EvalInputError(f"--names: {name!r} is {'listed twice' if name else 'empty'} (one name per "
                                 "submission)")
    resolved = [Path(s).resolve() for s in args.submissions]
    for k, path in enumerate(resolved):
        if path in resolved[:k]:
            raise EvalInputError(f"{args.submissions[k]}: submission listed twice")
    out = Path(args.out)
    gt = load_ground_truth(args.gt, config, args.split)
    cache = Path(args.cache) if args.cache else out / ".cache"
    entries = evaluate_submissions(gt, args.submissions, config, _sectors(args.sectors), cache, args.class_rule,
                                   names)
    if args.layout:
        from eval.paper_tables import write_layout

        print(write_layout(args.layout, entries, config, out))
        print(f"wrote {out / args.layout}.md, .csv and .html")
    else:
        _write_board(entries, config, out)
    return 0


def _write_board(entries, config, out: Path) -> None:
    """Tables and plots of the ranked entries (pandas and matplotlib are imported only here)."""
    from eval.leaderboard import primary_metric
    from eval.plots import plot_pr_curves, plot_sectors, plot_tp_errors
    from eval.tables import main_table, metric_definitions, sector_table, to_html, to_markdown

    table, better = main_table(entries, config)
    title = f"{config.name} leaderboard (ranked by {primary_metric(config)})"
    notes = metric_definitions(config)
    sectors = sector_table(entries, config)
    plots = [(f"precision-recall: {path.stem[3:]}", path.name) for path in plot_pr_curves(entries, config, out)]
    plots.append(("mean TP errors", plot_tp_errors(entries, config, out).name))
    pages = [("the leaderboard", "leaderboard.html")]
    if sectors is not None:
        sectors = sectors.loc[table.index]  # the main table's order on every page
        sector_better = {c: True for c in sectors.columns}
        sector_title = f"Angular-stratified {primary_metric(config)} (%)"
        pages.append(("by angular sector", "sectors.html"))
        plots.append(("by angular sector (plot)", plot_sectors(sectors, primary_metric(config), out).name))
        atomic_write_text(out / "sectors.md", f"# {sector_title}\n\n" + to_markdown(sectors, sector_better, 2))
        atomic_write_text(out / "sectors.csv", sectors.to_csv(float_format="%.17g"))
        atomic_write_text(out / "sectors.html", to_html(sectors, sector_better, sector_title, 2,
                                                        [f"{primary_metric(config)} in percent per sector of the "
                                                         "ego frame's azimuth.", *notes], pages[:1] + plots))
    atomic_write_text(out / "leaderboard.md", f"# {title}\n\n" + "\n\n".join(notes) + "\n\n"
                      + to_markdown(table, better))
    atomic_write_text(out / "leaderboard.csv", table.to_csv(float_format="%.17g"))
    atomic_write_text(out / "leaderboard.html", to_html(table, better, title, notes=notes, links=pages[1:] + plots))
    print(to_markdown(table, better))
    print(f"wrote leaderboard tables and plots to {out}")


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "evaluate":
        return _evaluate(args)
    if args.command == "leaderboard":
        return _leaderboard(args)
    config = resolve_config(args.name)
    sys.stdout.write(dumps(config.to_dict()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``evalkit``."""
    return run_cli(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
