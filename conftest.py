"""Every test (and every notebook under nbval) runs with the test flag: small budgets, same code.

Set here, at the repository root, so that it covers both tests/ and notebooks/ (nbval's kernels inherit
the environment of the pytest process).
"""

import os

os.environ.setdefault("PTZLAB_TEST", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
