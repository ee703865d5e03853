"""A Kalman filter on the 7-DOF ride model over the strut-top accelerometer and DTPS streams.

The vehicle (model.system) is driven by one ISO 8608 road track per wheel, each
the output of a shaping filter of white noise (:mod:`.road`); the augmented
continuous model is discretised exactly, process noise by Van Loan
(:mod:`.discrete`); streams are decimated to the analysis rate through a
low-pass the model carries too (:mod:`.resample`). filterpy's KalmanFilter is
the reference; the fast path is the steady-state (DARE) filter run as a
recursion vectorised over streams and chunks, with a steady RTS smoother
(:mod:`.filters`). A window gives estimates with covariance, innovations, NIS
and its chi-square test, the log-likelihood and ride metrics (:mod:`.window`);
the likelihood is maximised over named parameters with intervals from the
curvature (:mod:`.likelihood`).

Typical use::

    result = filter_window(y, fs_hz=1000.0, speed_kmh=speed, params=ZAFIRA_2001)
    result["tyre_deflection_front_left"], result.nis_test().consistent, result.log_likelihood
"""

from .discrete import (
    QUANTITIES,
    AntiAlias,
    FilterModel,
    Sensors,
    augmented_system,
    decimated,
    filter_model,
    van_loan,
)
from .filters import (
    FilterRun,
    ReferenceRun,
    SmootherGains,
    SteadyStateFilter,
    recursion,
    run_filterpy,
    run_steady_state,
    smooth_steady_state,
    smoother_gains,
    steady_state,
)
from .likelihood import (
    PARAMETER_NAMES,
    LikelihoodFit,
    fit_parameters,
    log_likelihood_grid,
    with_parameters,
)
from .resample import ANALYSIS_FS_HZ, Decimated, decimate, decimation_factor
from .road import RoadModel, envelope_tracks, road_block, track_coherence, track_psd_m3
from .window import (
    EstimatedRideMetrics,
    KalmanResult,
    NisTest,
    filter_window,
    log_likelihood,
    ride_metrics,
    run_kalman,
    speed_segments,
)

__all__ = [
    "ANALYSIS_FS_HZ", "PARAMETER_NAMES", "QUANTITIES", "AntiAlias", "Decimated",
    "EstimatedRideMetrics", "FilterModel", "FilterRun", "KalmanResult", "LikelihoodFit", "NisTest",
    "ReferenceRun", "RoadModel", "Sensors", "SmootherGains", "SteadyStateFilter",
    "augmented_system", "decimate", "decimated", "decimation_factor", "envelope_tracks",
    "filter_model", "filter_window", "fit_parameters", "log_likelihood", "log_likelihood_grid",
    "recursion", "ride_metrics", "run_filterpy", "run_kalman", "run_steady_state",
    "smooth_steady_state", "smoother_gains", "speed_segments", "steady_state", "road_block",
    "track_coherence", "track_psd_m3", "van_loan", "with_parameters",
]
