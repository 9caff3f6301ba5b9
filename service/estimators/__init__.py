"""Nutation estimation from body rates and hinge angle: pure, incremental, causal, on message time.

The fits, one model each, over numpy arrays; the compiled loops they share are in `kernels`:

    damped      a constant plus one damped mode (and a slow real mode beside it): tau, lambda, the wobble
    intervals   tau's 95 % interval from the decay rate (growth as growth, never a negative tau)
    real_mode   a constant plus one real exponential: the static divergence past the boundary
    blocks      block means in a fixed ring: the fits' data
    harmonic    the recent cycles at a fixed frequency, from sliding sums: wobble, amplitude, hinge response
    scan        the best frequency over a grid: a start when the fit has lost the nutation
    kernels     the numba kernels

Samples are averaged in blocks of at most 1/16 of a nutation period before they are fitted (about 1 %
of the information lost, tau unbiased). How the monitor uses these is in
`nutmon/service/monitor/README.md`.

May import: numpy, numba; nothing else of nutmon.
"""

from nutmon.service.estimators.blocks import MAX_BLOCKS, BlockAverager
from nutmon.service.estimators.damped import FitResult, fit_damped_mode, with_channel, with_model_error
from nutmon.service.estimators.harmonic import RecentCycles, harmonic_fit
from nutmon.service.estimators.intervals import Z95, TauInterval, tau_interval
from nutmon.service.estimators.real_mode import RealModeFit, fit_real_mode
from nutmon.service.estimators.scan import profile_scan

__all__ = [
    "MAX_BLOCKS",
    "Z95",
    "BlockAverager",
    "FitResult",
    "RealModeFit",
    "RecentCycles",
    "TauInterval",
    "fit_damped_mode",
    "fit_real_mode",
    "harmonic_fit",
    "profile_scan",
    "tau_interval",
    "with_channel",
    "with_model_error",
]
