"""Every test (and every notebook under nbval) runs with the test flag: small budgets, same code."""
import os

os.environ.setdefault("PTZLAB_TEST", "1")
