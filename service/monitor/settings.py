"""Every setting and threshold of the monitor, in one frozen dataclass, each with the reason for its value.

Times are seconds of message time unless a name says wall; rates in 1/s; angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

from nutmon.service.estimators import Z95  # the checks' 95 % quantile, re-exported with the settings

__all__ = ["Z95", "MonitorSettings"]


@dataclass(frozen=True)
class MonitorSettings:
    """The operator's settings first (command-line options), then the thresholds."""

    # --- the operator's settings ------------------------------------------------------------------
    estimate_period: float = 1.0  # s between estimates
    housekeeping_period: float = 10.0  # s between housekeeping messages
    margin_warning: float = 0.1  # Eq. 39 margin below which STABILITY_MARGIN_LOW is raised
    stale_after: float = 5.0  # wall s without telemetry before TELEMETRY_STALE (the node only)

    # --- bounded state ------------------------------------------------------------------------------
    # spacecraft monitored at once: a config for one more evicts the one heard from least recently
    # (each holds a window of at most max_blocks blocks: the memory per craft is fixed)
    max_crafts: int = 4096
    # spacecraft ids seen without a configuration, remembered (to report each once): the oldest go first
    max_unknown_crafts: int = 1024

    # --- restarts ---------------------------------------------------------------------------------
    # relative spin change that re-predicts and restarts: 1 % moves lambda and tau by about 1 %, the
    # size of a converged interval
    spin_restart: float = 0.01
    # the prediction's own relative 1-sigma (mass-property knowledge): TAU_INCONSISTENT compares
    # |tau_hat - tau_pred| with tau_sigmas sqrt(sigma_tau^2 + (tolerance tau_pred)^2)
    prediction_tolerance: float = 0.02
    # 3, as every other check, not 1.96: a converged estimate is judged every estimate for the rest of
    # the run, and its error drifts slowly, so a 95 % bar is crossed somewhere in many honest runs (1 of 10
    # torque-step runs at 1e-4 rad/s once they converge); the tolerance above covers a real mismatch
    tau_sigmas: float = 3.0
    # the fit starts after the other (appendage) modes have died out: this many of their time constants
    # (e^-3 = 5 % left), but never later than settle_cap after a restart
    settle_time_constants: float = 3.0
    # a mode faster than this share of the nutation's tau is waited out; a slower real one is fitted
    # beside the nutation instead (3 of its time constants then stay under one nutation tau)
    fast_mode_share: float = 1.0 / 3.0
    settle_cap: float = 120.0
    # a channel's weight in the slow-mode fit uses at least this share of its own spread as its sigma:
    # a noise-free channel's residual is the linear model's error (~eps^2), not noise, and must not take
    # all the weight
    channel_sigma_floor: float = 1e-4
    # lower bound of the predicted nutation frequency used to size windows, rad/s (a period of 17 h)
    min_lambda: float = 1e-4

    # --- the fit ----------------------------------------------------------------------------------
    # block means per nutation period: a block scales the mode by sinc(pi/16) (about 1 % information lost)
    blocks_per_period: int = 16
    # window cap in blocks: 256 nutation periods, enough for a 0.1 % tau at 1e-4 rad/s noise
    max_blocks: int = 4096
    # the fit is repeated when the window has grown by this fraction of itself (or a block): 1/64 of the
    # information moves tau by ~1/128 of its sigma, and a 4096-block window costs a refit per 64 blocks
    refit_divisor: int = 64
    # data span, in nutation periods, before a fit is attempted: fewer cannot separate decay from phase
    min_cycles: float = 1.5
    # ... or this many predicted decay times when the nutation dies faster than that (e^-3: 5 % left)
    min_decay_times: float = 3.0
    # the model-error check repeats the fit without this share of the oldest data (the window-start
    # sensitivity): a third leaves two thirds of the information, so the noise part stays small
    model_check_share: float = 1.0 / 3.0
    # ... and this many periods before one is called converged: over fewer the estimate is outside the
    # asymptotic regime its covariance describes (at 1e-4 rad/s, 1.5 cycles gave 3-sigma outliers)
    converged_min_cycles: float = 3.0
    # tau's relative 1-sigma below which the estimate is "converged"
    converged_rel_sigma: float = 0.03
    # relative residual per gyro axis above which the model does not explain the data: no verdict
    fit_quality_limit: float = 0.3
    # a fitted frequency further than this from the last one triggers a profile scan
    rescan_lambda_change: float = 0.2
    # the profile scan: lambda in [0.7, 1.3] x prediction, steps of pi/(4 span) (phase error < pi/4)
    rescan_range: tuple[float, float] = (0.7, 1.3)
    rescan_max_points: int = 2000
    # "growing" (and a growth time) needs a decay rate this many sigmas below zero, like every other
    # verdict here: at the 95 % one-sided level a decaying torque step's fit, the step inside its window
    # and not yet found, claimed an 81-s growth (1 run in 2700 of the scorecard)
    growing_sigmas: float = 3.0
    # raise NUTATION_GROWING only after this many estimates, and never before a nutation period
    growing_min_estimates: int = 3

    # --- the recent cycles (wobble, stall) ---------------------------------------------------------
    # span of the recent-cycles window, nutation periods: enough for a harmonic fit of one frequency
    recent_periods: float = 2.0
    # the recent-cycles fit needs this share of its span and at least 8 blocks
    recent_min_share: float = 0.85
    # the amplitude must be this many noise sigmas before a fit starts or the hinge is compared with it
    snr_min: float = 5.0
    # below this w_y amplitude (rad/s) there is no nutation to damp (gyro resolution)
    nutating_min_rate: float = 1e-7
    # hinge motion at the nutation frequency, as a fraction of Eq. 11's forced response: below
    # stall_ratio the damper is stalled, above moving_ratio it moves again (hysteresis between them)
    stall_ratio: float = 0.15
    moving_ratio: float = 0.4
    # a hinge follows the nutation freely (Eq. 11) when its motion is at least this share of the forced
    # response: zeta from the wobble (Eq. 46, a free hinge's equilibrium) only then
    free_ratio: float = 0.8
    # ... and the ratio's noise (hinge sensor, gyro) must leave it this many sigmas beyond the threshold:
    # a stall claimed at 3 sigma, with 3 estimates in a row, is not made of noise
    stall_sigmas: float = 3.0
    # a wobble step (a new constant torque): the recent mean moved by more than step_sigmas of both
    # uncertainties and more than step_share of the wobble plus nutation amplitude
    step_sigmas: float = 10.0
    step_share: float = 0.05
    # the share of the shift the fitted slow mode explains that is taken as its uncertainty (its rate
    # and amplitude from a window that may hold a few of its time constants)
    step_model_share: float = 0.25
    # zeta from the wobble (Eq. 46) only when both beta_w and w_yw are this many sigmas
    zeta_wobble_sigmas: float = 10.0

    # --- static divergence --------------------------------------------------------------------------
    # block means of beta and w_y over period/8, clamped to [2, 30] s: slow enough to average the
    # nutation out, fast enough for a divergence of tens of seconds
    drift_block_periods: float = 1.0 / 8.0
    drift_block_range: tuple[float, float] = (2.0, 30.0)
    drift_blocks: int = 5  # blocks needed before the real-exponential fit is tried
    drift_min_beta: float = 1e-3  # rad of exponential hinge motion: far above sensor noise on a mean
    # a divergence must persist this many nutation periods of drift blocks before it is raised: a torque's
    # forced response rises for half a cycle, then turns
    divergence_persist_periods: float = 0.5
    # the growth rate must stand this many sigmas clear of zero to raise, and below zero to clear
    drift_sigmas: float = 3.0
    # the exponential must explain the hinge means: residual rms below this share of its amplitude
    drift_fit_share: float = 0.1
    # the blocks must span this many e-folding times of the growth fitted: over less, a growing and a
    # decaying exponential (a slow mode settling) differ by curvature the blocks do not resolve, and the
    # fit's own variance, from residuals that are model error more than noise, cannot tell them apart
    drift_min_efolds: float = 1.0
    # the residual nutation must stand this many 1-sigmas above the requirement to raise its alarm
    residual_sigmas: float = 3.0
    # the linear model's relative error (eps^2 of the decay rate) above which the oldest blocks, where
    # the nutation was that large, leave the window: a third of what converged allows
    linear_eps2_max: float = 0.01
    # a step found inside the fit window must explain this share of the fit's residual (a step that
    # explains less is fitting a smooth misfit: a nonlinear decay, stick-slip)
    step_explains: float = 0.85

    # --- damper health (damper.py) ----------------------------------------------------------------
    # the identified hinge is judged against its design only beyond these shares of the design value
    # (DAMPER_DEGRADED, SPRING_MISMATCH): a dashpot's b moves some per cent with temperature and a spring's
    # K with manufacture; an interval that clears the design by less is a hinge within its tolerance
    damper_tolerance: float = 0.10
    spring_tolerance: float = 0.10
    # 1-sigma of K and b relative to their values for the hinge to be called identified (95 %: ~5 %)
    identified_rel_sigma: float = 0.025
    # the linear model's own accuracy for K and b (relative 1-sigma), beside what the fit's covariance
    # says: on noise-free nonlinear runs (the scorecard's medium-boom classes, pure and generic starts)
    # the last identified K was off by up to 0.1 % and b by up to 0.4 %, and intervals without it held
    # the truth in 36-72 % of the identified estimates
    identification_floor: float = 0.0025
    # the mode shape's amplitude variance may be widened this much (its 1-sigma 10x) to agree with the
    # eigenvalue before the two are called inconsistent: beyond it a geometry or spin that is not the
    # spacecraft's is likelier than amplitude errors ten times their noise
    inconsistent_inflation: float = 100.0
    # the friction's equivalent damping (a design T_ST; a describing function that holds for a hinge
    # sliding all cycle, not one that sticks part of it) is known to this share of itself: its 1-sigma in b
    friction_rel_sigma: float = 0.5
    # friction beyond this share of the dissipation keeps b from being identified: the dashpot is not
    # separable from it (spring_switch on its high spring: the preset's 0.02 N m made b 3621 for 1400)
    friction_share_max: float = 0.1
    # how much higher than Eq. 44's residual a stalled nutation cone may read (it approaches the residual
    # from above): 13 % at the stiction run's stall (0.564 N m for 0.5), 7.5 % on galileo_low_spin's at
    # 0.017 deg (0.0215 for 0.02), 0.9 % once settled: the stiction torque's interval reaches that far down
    stall_creep: float = 0.15
    # the what-ifs are made again once K or b has moved this many of its 1-sigmas, or the spin this share:
    # below it their change is far inside what the intervals already say
    what_if_sigmas: float = 0.1
    what_if_spin_change: float = 1e-4
    # the newest model_check_share of the window identifies the hinge apart when it differs from the whole
    # window's by this many sigmas (a hinge that changed mid-run): 4, not 3, as it is judged once a
    # nutation period over overlapping data for the rest of a run
    hinge_change_sigmas: float = 4.0
    # the fit waits out and trims the identified hinge's other modes, not the design's, once the design's
    # K or b is outside its 95 % interval and off it by more than this share (an off-design boom mode
    # trimmed as the design's biased tau by 3e-4: fit_window.identified_modes)
    fit_modes_share: float = 0.05
    # the hinge is identified again once per nutation period or this share of the fit's span, whichever
    # is longer (its K and b move with the window's information, a share of it per share of its span)
    identify_span_share: float = 0.1
