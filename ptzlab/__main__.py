import sys

try:
    from ptzlab.base import runtime  # noqa: F401  (refuses to load when 'ptzlab' is the clone's folder)
    from ptzlab.cli import main
except ImportError as err:
    if (
        getattr(sys.modules.get("ptzlab"), "__file__", None) is None
    ):  # ptzlab.base.runtime.namespace_trap
        print(f"python -m ptzlab: error: {err}", file=sys.stderr)
        sys.exit(2)
    raise

sys.exit(main())
