"""``python -m ptzlab exercises build|grade|gradescope|autograde|list``: student versions, grading (here or
on Gradescope: :mod:`ptzlab.exercises.gradescope`), the exercise table."""

from __future__ import annotations

import argparse

from ptzlab.base.data_paths import notebooks_dir
from ptzlab.base.inputs import InputError, int_in, seconds_budget
from ptzlab.base.output_files import check_output_dir, check_output_file
from ptzlab.exercises import exercises, gradescope, total_points
from ptzlab.exercises.grade import DEFAULT_CHECK_TIMEOUT, DEFAULT_TIMEOUT, details_path, grade
from ptzlab.exercises.gradescope import VISIBILITIES
from ptzlab.exercises.notebooks import MarkerError, build
from ptzlab.exercises.sandbox import KINDS


def _parse(argv):
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab exercises",
        description="Exercises: build the student notebooks, grade submissions.",
    )
    sub = parser.add_subparsers(dest="action", required=True)
    build_cmd = sub.add_parser(
        "build", help="write the student notebooks (solutions stripped, checks kept)"
    )
    build_cmd.add_argument("--out", required=True, help="folder for the student notebooks")
    build_cmd.add_argument(
        "--notebooks",
        default=str(notebooks_dir()),
        help="the instructor's notebooks (default: the repository's notebooks/)",
    )
    grade_cmd = sub.add_parser(
        "grade", help="grade a folder of submitted notebooks into a CSV score table"
    )
    grade_cmd.add_argument("folder", help="DIR/<student>/*.ipynb, or notebooks directly in DIR")
    grade_cmd.add_argument(
        "--out", default="scores.csv", help="score table (default scores.csv); details beside it"
    )
    grade_cmd.add_argument(
        "--timeout", type=seconds_budget, default=DEFAULT_TIMEOUT, help="seconds per notebook"
    )
    grade_cmd.add_argument(
        "--check-timeout",
        type=seconds_budget,
        default=DEFAULT_CHECK_TIMEOUT,
        help="seconds per exercise",
    )
    grade_cmd.add_argument(
        "--sandbox",
        choices=KINDS,
        default="auto",
        help="bwrap (bubblewrap builds the box), user (the grader builds it; needs root) "
        "or auto (bwrap when it runs)",
    )
    grade_cmd.add_argument(
        "--jobs", type=int_in(1, 64), default=1, help="students graded at once (default 1)"
    )
    scope = sub.add_parser(
        "gradescope", help="write a Gradescope autograder zip that runs this grader"
    )
    scope.add_argument(
        "--out", default="autograder.zip", help="the zip to upload (default autograder.zip)"
    )
    scope.add_argument(
        "--lessons", default="all", help="notebooks graded, e.g. 01,05 (default all)"
    )
    scope.add_argument(
        "--timeout", type=seconds_budget, default=DEFAULT_TIMEOUT, help="seconds per notebook"
    )
    scope.add_argument(
        "--check-timeout",
        type=seconds_budget,
        default=DEFAULT_CHECK_TIMEOUT,
        help="seconds per exercise",
    )
    scope.add_argument(
        "--sandbox", choices=KINDS, default="auto", help="as for grade (default auto)"
    )
    scope.add_argument(
        "--visibility",
        choices=VISIBILITIES,
        default="visible",
        help="when students see the tests and the score (default visible)",
    )
    auto = sub.add_parser(
        "autograde",
        help="grade ROOT/submission into ROOT/results/results.json "
        "(what the bundle's run_autograder calls)",
    )
    auto.add_argument(
        "--root", default="/autograder", help="the autograder folder (default /autograder)"
    )
    sub.add_parser("list", help="the exercises with their points")
    return parser.parse_args(argv)


def cli(argv: list[str]) -> int:
    args = _parse(argv)
    if args.action == "list":
        for e in exercises():
            print(f"{e.id:26s} {e.points} pt  {e.title}")
        print(f"{'total':26s} {total_points()} points")
        return 0
    if args.action == "build":
        from pathlib import Path

        if not Path(args.notebooks).is_dir():
            raise InputError(f"--notebooks {args.notebooks} is not a folder")
        out = check_output_dir(args.out, make_dirs=True)
        try:
            written = build(args.notebooks, out)
        except (MarkerError, ValueError, FileNotFoundError) as err:
            raise InputError(str(err)) from None
        print(f"wrote {len(written)} student notebooks to {out}")
        return 0
    if args.action in ("gradescope", "autograde"):
        return _gradescope(args)
    if args.jobs < 1 or args.timeout <= 0 or args.check_timeout <= 0:
        raise InputError("--jobs, --timeout and --check-timeout must be positive")
    out = check_output_file(args.out, make_dirs=True)
    try:
        table = grade(
            args.folder, out, args.timeout, args.check_timeout, sandbox=args.sandbox, jobs=args.jobs
        )
    except (FileNotFoundError, ValueError) as err:
        raise InputError(str(err)) from None
    for row in table:  # a student folder's name may hold terminal control characters: shown as '?'
        name = "".join(c if c.isprintable() else "?" for c in row["student"])
        print(f"{name:30s} {row['total']:3d} / {row['max']}")
    print(f"wrote {out} and {details_path(out)}")
    return 0


def _gradescope(args) -> int:
    if args.action == "autograde":
        try:
            results, ran = gradescope.autograde(args.root)
        except ValueError as err:
            raise InputError(str(err)) from None
        print(f"score {results['score']}: wrote {args.root}/results/results.json")
        return 0 if ran else 1
    out = check_output_file(args.out, make_dirs=True)
    try:
        settings = gradescope.Settings(
            gradescope.parse_lessons(args.lessons),
            args.timeout,
            args.check_timeout,
            args.sandbox,
            args.visibility,
        ).check()
        names = gradescope.build_bundle(out, settings)
    except ValueError as err:
        raise InputError(str(err)) from None
    points = sum(e.points for e in exercises() if e.notebook[:2] in settings.lessons)
    print(
        f"wrote {out}: {len(names)} files, lessons {', '.join(settings.lessons)} ({points} points); upload it "
        f"as the assignment's autograder (Gradescope: Configure Autograder, zip file upload)"
    )
    return 0
