"""The ``python -m ptzlab fig4`` command line, and where a Figure 4 run writes.

A run writes its ``fig4.json`` and plots to ``--out-dir`` (or the ``--results`` file's folder) and its policy
weights to ``--policies-dir`` (default ``<results folder>/policies``). The shipped ``results/fig4.json`` and
``weights/policies/`` (of :func:`ptzlab.base.data_paths.output_root`: the checkout's ``assets/``) are the default only for a run at the shipped
protocol that passes ``--replace-shipped``: a run at other settings (``--episodes-per-room 1``, the test
budgets of ``PTZLAB_TEST=1``) never writes them (:func:`check_shipped_targets`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ptzlab.base import data_paths
from ptzlab.base.inputs import InputError, int_in, seed_value, thread_count
from ptzlab.base.output_files import check_output_dir, check_output_file
from ptzlab.base.runtime import machine_description, running_as_test
from ptzlab.paper.fig4.report import findings_text, results_table
from ptzlab.paper.plots import plot_fig4
from ptzlab.paper.results import default_fig4_path, load_fig4
from ptzlab.ptz.presets import PRESETS, get_preset


def shipped_policies_dir() -> Path:
    """``weights/policies/`` where :mod:`ptzlab.base.data_paths` writes it (the checkout's ``assets/``): the shipped
    Figure 4 policies."""
    return data_paths.output_path("weights/policies")


def output_paths(results_path=None, policies_dir=None) -> tuple[Path, Path]:
    """Where a run writes: its ``fig4.json`` (default the shipped ``assets/results/fig4.json``) and its
    policies: ``policies_dir``, else the shipped folder for the shipped results and ``<results folder>/policies``
    for any other results file (a run of one's own never writes the shipped weights)."""
    results_path = Path(results_path or default_fig4_path())
    if policies_dir is None:
        policies_dir = (
            shipped_policies_dir()
            if _same_path(results_path, default_fig4_path())
            else results_path.parent / "policies"
        )
    return results_path, Path(policies_dir)


def _same_path(a, b) -> bool:
    return Path(a).expanduser().resolve() == Path(b).expanduser().resolve()


def check_shipped_targets(
    results_path, policies_dir, replace_shipped: bool, settings: str | None = None
) -> None:
    """Refuse, before any work, a run that would write the shipped ``assets/results/fig4.json`` or
    ``assets/weights/policies/`` unless ``replace_shipped`` (``--replace-shipped``), and refuse it outright
    under the test flag or at ``settings`` other than the shipped protocol (a string naming them): such a
    run writes to a folder of its own (``--out-dir`` and ``--policies-dir``).

    Raises
    ------
    InputError
        one line naming the shipped file or folder and what to pass instead.
    """
    shipped = [
        str(p)
        for p, ref in ((results_path, default_fig4_path()), (policies_dir, shipped_policies_dir()))
        if _same_path(p, ref)
    ]
    if not shipped:
        return
    where = " and ".join(repr(p) for p in shipped)
    if running_as_test():
        settings = "the test budgets (PTZLAB_TEST=1)"
    if settings is not None:
        raise InputError(
            f"a fig4 run at {settings} would write the shipped {where}; it writes to a folder of "
            "its own: pass --out-dir DIR and --policies-dir DIR"
        )
    if not replace_shipped:
        raise InputError(
            f"this fig4 run would write the shipped {where}; pass --replace-shipped to replace them "
            "on purpose, or --out-dir DIR (and --policies-dir DIR) for a run of your own"
        )


def parser(description: str) -> argparse.ArgumentParser:
    """The arguments of ``python -m ptzlab fig4`` (numbers bounded: a bad value is refused before any work)."""
    ap = argparse.ArgumentParser(prog="python -m ptzlab fig4", description=description)
    ap.add_argument("--preset", default="classroom", choices=sorted(PRESETS))
    ap.add_argument(
        "--only", default=None, help="comma-separated policy names, e.g. 2k_ptz_lstm_1,60k_lstm_15"
    )
    ap.add_argument("--episodes-per-room", type=int_in(1, 10_000), default=None)
    ap.add_argument(
        "--e2e-samples",
        type=int_in(1, 10_000_000),
        default=None,
        help="training pairs per end-to-end policy",
    )
    ap.add_argument("--ptz-epochs", type=int_in(1, 100_000), default=None)
    ap.add_argument("--seed", type=seed_value, default=0)
    ap.add_argument("--force", action="store_true", help="retrain and re-evaluate existing results")
    ap.add_argument(
        "--results",
        default=None,
        help="fig4.json path (default assets/results/fig4.json; the plots are drawn beside it)",
    )
    ap.add_argument(
        "--out-dir",
        default=None,
        metavar="DIR",
        help="folder for fig4.json and the plots (instead of --results): a run of one's own",
    )
    ap.add_argument(
        "--policies-dir",
        default=None,
        metavar="DIR",
        help="folder of the policy weights (default assets/weights/policies for the shipped results, "
        "else <results folder>/policies)",
    )
    ap.add_argument(
        "--replace-shipped",
        action="store_true",
        help="allow this run to replace the shipped assets/results/fig4.json and assets/weights/policies "
        "(only at the shipped protocol, never under PTZLAB_TEST=1)",
    )
    ap.add_argument(
        "--make-dirs",
        action="store_true",
        help="create the parent folders of --results / --out-dir",
    )
    ap.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch intra-op threads (1 is much faster when other jobs share the cores)",
    )
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--plot-only",
        action="store_true",
        help="redraw the figures and print the table from the results file; train nothing",
    )
    ap.add_argument(
        "--plot-dir",
        default=None,
        metavar="DIR",
        help="with --plot-only: where the figures go (default beside --results, else results/ of "
        "the data folder ptzlab writes to; never the installed package)",
    )
    return ap


def results_file(args) -> Path:
    """The run's ``fig4.json``: in ``--out-dir``, the ``--results`` file or the shipped one (checked writable)."""
    if args.out_dir is not None:
        return check_output_dir(args.out_dir, "--out-dir", args.make_dirs) / "fig4.json"
    if args.results is not None:
        return check_output_file(args.results, "--results", args.make_dirs)
    return default_fig4_path()


def plot_only(results_path: Path | None, plot_dir=None) -> list[Path]:
    """``--plot-only``: redraw the figures and print the tables of ``results_path`` (default ``results/fig4.json``
    where :mod:`ptzlab.base.data_paths` finds it); nothing trained. The figures go to ``plot_dir``, by default beside
    a given results file and otherwise into ``results/`` of :func:`ptzlab.base.data_paths.output_root` (never the
    installed package). A missing file, one without policies or one lacking a key is a one-line InputError
    before any drawing. Returns the PNGs written."""
    # lazy: the driver imports this module at its top (a cycle otherwise)
    from ptzlab.paper.fig4 import driver as fig4

    given = results_path is not None
    if given and not Path(results_path).is_file():
        raise InputError(
            f"--plot-only: results file {str(results_path)!r} does not exist (write it with "
            "python -m ptzlab fig4, or give --results FILE)"
        )
    results_path = Path(results_path) if given else data_paths.find("results/fig4.json")
    out = load_fig4(
        results_path, complete=True
    )  # a record that lacks a key is named before any drawing
    if not out["policies"]:
        raise InputError(
            f"--plot-only: {results_path} holds no policies (python -m ptzlab fig4 trains and "
            "records them)"
        )
    if plot_dir is None:
        plot_dir = results_path.parent if given else data_paths.output_path("results")
    written = plot_fig4(out, check_output_dir(plot_dir, "--plot-dir", True))
    for png in written:
        print(f"wrote {png}")
    print(results_table(out))
    print(findings_text(out))
    fig4.print_panel_c(out)
    return written


def cli(argv: list[str]) -> int:
    """``python -m ptzlab fig4`` (see :mod:`ptzlab.paper.fig4.driver`).

    Every argument, the output paths and the results file are checked before any policy is trained; a bad
    one is a one-line error (exit status 2) naming it.
    """
    # lazy: the driver imports this module at its top (a cycle otherwise)
    from ptzlab.paper.fig4 import driver as fig4

    ap = parser(fig4.__doc__.split("\n")[0])
    args = ap.parse_args(argv)
    if args.only is not None:
        try:
            fig4.select_specs(args.only)
        except ValueError as err:
            ap.error(f"--only: {err}")
    if args.results is not None and args.out_dir is not None:
        ap.error("give --results FILE or --out-dir DIR, not both")
    if args.plot_only:
        given = args.out_dir is not None or args.results is not None
        plot_only(results_file(args) if given else None, args.plot_dir)
        return 0
    results_path, policies_dir = output_paths(results_file(args), args.policies_dir)
    if args.policies_dir is not None:
        check_output_dir(policies_dir, "--policies-dir", args.make_dirs)
    overrides = [
        f"--{name.replace('_', '-')} {value}"
        for name, value in (
            ("episodes_per_room", args.episodes_per_room),
            ("e2e_samples", args.e2e_samples),
            ("ptz_epochs", args.ptz_epochs),
            ("seed", args.seed or None),
        )
        if value is not None
    ]
    check_shipped_targets(
        results_path,
        policies_dir,
        args.replace_shipped,
        settings=", ".join(overrides) if overrides else None,
    )
    load_fig4(results_path, complete=True)  # a corrupt results file is refused before any training
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    preset = get_preset(args.preset)  # the one place a preset name is looked up
    budgets = fig4.Fig4Budget.for_preset(preset)
    for name in ("episodes_per_room", "e2e_samples", "ptz_epochs"):
        if getattr(args, name) is not None:
            setattr(budgets, name, getattr(args, name))
    t0 = time.perf_counter()
    out = fig4.run_fig4(
        preset,
        only=args.only,
        results_path=results_path,
        policies_dir=policies_dir,
        seed=args.seed,
        force=args.force,
        budget_override=budgets,
        progress=not args.no_progress,
        replace_shipped=args.replace_shipped,
    )
    print(results_table(out))
    print(findings_text(out))
    fig4.print_panel_c(out)
    print(f"fig4 finished in {time.perf_counter() - t0:.0f} s on {machine_description()}")
    return 0
