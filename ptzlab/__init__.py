"""ptzlab: visual pre-training for navigation from noise (a teaching reproduction of Wang et al.).

Public entry points (imported lazily so that ``import ptzlab`` stays fast):
``ptzlab.load_encoder(path)``, ``ptzlab.load_policy(path)``, ``ptzlab.running_as_test()``.
"""
from ptzlab.runtime import running_as_test

__version__ = "0.1.0"


def load_encoder(path):
    """A PTZ encoder in eval mode; ``module(x)`` maps (N, 6, C, C) in [-1, 1] to (N, 3) (p, t, z)."""
    from ptzlab.models import load_encoder as _load

    return _load(path)


def load_policy(path):
    """A navigation policy (PTZ-enabled or end-to-end) in eval mode, from a ptzlab checkpoint."""
    from ptzlab.policy import load_policy as _load

    return _load(path)


__all__ = ["load_encoder", "load_policy", "running_as_test", "__version__"]
