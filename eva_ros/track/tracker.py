"""A tracker with memory: an extended Kalman filter on the ball's 3-D position and
velocity in base_link across windows, and its collision prediction with uncertainty.

**State** ``(x, y, z, vx, vy, vz)`` in ``base_link`` (m, m/s). The drone is treated as
static over a throw (~1 s; hovering drift of a few cm/s is left to the process noise),
so ``base_link`` serves as an inertial frame.

**Process** (as the labels' free flight, docs/labels.md): ``dv/dt = -g z - k |v| v``,
integrated by RK4 over each step's dt (whatever the stamps say, 20 ms for a window
stream). Default ``k`` and ``g`` are the simulator's foam ball (:mod:`.flight`). Process
noise: white acceleration of spectral density ``accel_noise`` (m^2/s^3) on every axis
(spin, gusts, the drone's own drift), plus the uncertainty of ``k``: an acceleration
error ``dk |v|^2`` along the velocity, spectral density ``(drag_k_std |v|^2)^2 *
drag_noise_s``. Transition Jacobian: second order in dt of the drag's linearisation.

**Measurement** per window: the ball's centre ``(u, v)`` in sensor px (full resolution,
sub-pixel) and its apparent radius ``r`` (px), each with a standard deviation, through
:class:`~eva_ros.track.camera.CameraModel`: the centre is the pinhole projection of the
3-D position, ``r = f R_ball / Z`` with Z the depth along the optical axis and ``f = (fx
+ fy) / 2`` (as the detector's targets, eva_ros.learn.dataset, taken at the window's
middle: step with ``t_s`` = the middle and ``t_ref_s`` = the end, the stamp TTC is
counted from). Depth comes from size; the rate of expansion of r informs the velocity
along the line of sight, hence the TTC. Updates are gated (a detection whose squared
Mahalanobis distance, 3 dof, exceeds ``gate_chi2`` under every model is rejected and
counted) and iterated (relinearised at their own result while that matters: precise
detections after a new track's vague prior). A detection may also carry the centre's
image velocity ``(du, dv)`` px/s, measured on the window's own events
(:func:`eva_ros.track.refine.refine`'s motion fit): once the centre and radius are taken
in, each model is corrected again by it, the time derivative of the projection
(``du = fx (dX Z - X dZ) / Z^2``, the same for v), an EKF update gated at
``motion_gate_chi2`` (``use_motion``), whose likelihood under each model also weighs the
hand's probability (below; ``motion_mode_evidence``). From centres alone, the lateral velocity is a
difference of pixel noise over 20 ms; from the window's events it is a few px/s.

**The thrower's hand**: before the release the ball is carried and accelerated by the
hand, which free flight cannot explain. Beside the free flight runs a second model, the
hand (no gravity, white acceleration of spectral density ``hand_accel_noise``), as an
interacting multiple model: each step the hand lets go with probability ``1 - exp(-dt /
hand_release_s)`` (a ball in flight never returns), the free flight's prior is mixed
from both by those probabilities, each model takes the detection, and the hand's
probability follows the two innovations' likelihoods (the centre and radius', then the
image velocity's: a ball just let go moves as free flight predicts, within a few px/s,
where the hand's wide random acceleration spreads its prediction thin). A new track is
in the hand with probability ``hand_prior`` (0: no hand model). Once that probability is below
``hand_drop_p`` the hand model is dropped for the rest of the track. Collision
predictions always come from the free flight's state.

**Track states**: ``'no_ball'`` (no track), ``'in_hand'`` (a track whose hand
probability is above ``hand_threshold``, or has not yet been below it after a detection:
no prediction, the throw is not decided yet; a ball lost from view in the hand does not
start predicting because the chance of a release alone has let the hand's probability
decay while no detection showed a free flight; nor does a track whose free flight, when
a detection first makes it the likelier, moves away from the drone's plane (vx above
``min_approach_mps``): a thrown object comes at the drone, so such a track was started
wrong, e.g. on the hand's inflated radius, or follows a ball that is no threat),
``'tracking'`` (updated in this window), ``'coasting'`` (not updated in this window: the
ball out of view, not detected or gated out; predict only, the covariance grows). A
detection without a track starts one: position from the detection (depth from size, its
covariance through the inverse projection), velocity prior ``init_speed_mps`` towards
the drone origin with a large isotropic spread. A track ends when the ball has passed
the drone's plane (``x < -pass_margin_m``), after coasting longer than ``max_coast_s``,
when the position's uncertainty exceeds ``max_position_std_m``, or after ``max_rejects``
gated-out detections in a row (then the last one starts a new track);
:meth:`BallTracker.reset` ends it on a stream restart, and so does a stamp that goes
backwards (counted in ``TrackerStats.restarts``).

**The thrower's aim**: once per track, at the first update (a detection after the
track's first) with free flight the likelier and the flight approaching the drone's
plane, the free flight is updated by a measurement of its crossing of x = 0 at the drone
origin, standard deviation ``aim_std_m`` in y and z (an iterated EKF update through the
crossing's Jacobian, by central differences): the prior that a thrown object is aimed at
the drone. While the flight does not approach, the aim waits for the next update.

**Prediction** by the label rule: the state is flown on (with drag) to its crossing of
x = 0 (:func:`~eva_ros.track.flight.crossing`): collision point (y, z) and TTC; when it
does not approach (vx >= -``min_approach_mps``) or would cross later than ``horizon_s``,
the closest approach to the drone origin within the horizon. Uncertainty by the
unscented transform: 15 sigma points over the state and ``k`` (7 dimensions: the centre
and +- sqrt(3) standard deviations along each axis of a Cholesky factor), flown together
in one batch. The covariance is taken about the centre point (the reported prediction:
the label rule applied to the estimated state), and the future white acceleration adds
``accel_noise T^3 / 3`` to the variances of y and z (T the time to collision) and that
over vx^2 to TTC's. The closest approach of a ball believed receding is now for every
sigma point, and that of a slow lob still approaching at the horizon is at the horizon;
the TTC's spread then takes, for each such point, the instant its straight line at its
present velocity was closest (-p.v / |v|^2), or its closest approach beyond the horizon
(searched over ``horizon_s`` more), so that it is the uncertainty of the instant rather
than 0 (the reported TTC stays clipped).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from eva_ros.errors import ConfigError, WindowError
from eva_ros.track import flight
from eva_ros.track.camera import CameraModel

NO_BALL = 'no_ball'
TRACKING = 'tracking'
COASTING = 'coasting'
IN_HAND = 'in_hand'
TRACK_STATES = (NO_BALL, TRACKING, COASTING, IN_HAND)
"""Values of :attr:`TrackEstimate.state` (module doc)."""
PREDICTING = (TRACKING, COASTING)
"""The states with a collision prediction (a free-flying track)."""

CROSSING = 'crossing'
CLOSEST = 'closest'
"""Values of :attr:`TrackEstimate.case`: the label rule's two cases (docs/labels.md)."""

_MIN_DEPTH_M = 0.05
"""A ball centre closer to the camera plane than this (m) cannot be projected."""
_MAX_STEP_S = 0.05
"""Longest RK4 step of the filter's prediction (s): k |v| h < 0.04, errors of a um."""
_EYE3 = np.eye(3)
_EYE6 = np.eye(6)
_UT_SPREAD = math.sqrt(3.0)
"""Sigma points at +- sqrt(3) standard deviations along each axis: they match the
Gaussian's fourth moment on every axis (the unscented transform's kappa = 3 - n)."""
_EPS_S = 1e-9
"""Slack (s) on time limits, for stamps that add up with rounding."""
_MAX_ITER = 5
"""Most linearisations of one update (the iterated EKF, BallTracker._update)."""


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of :class:`BallTracker` (m, s, px); :meth:`validate` checks them."""

    drag_k: float = flight.DRAG_K
    """Drag k (1/m) of ``dv/dt = -g z - k |v| v``: the simulator's foam ball, 0.0767."""
    drag_k_std: float = flight.DRAG_K_STD
    """Uncertainty of k (1/m): the simulator's range of Cd 0.40-0.55, 0.0070."""
    drag_noise_s: float = 0.25
    """Time (s) over which an error of k acts like white noise in the filter (its
    spectral density is ``(drag_k_std |v|^2)^2`` times this); the collision prediction
    carries k's uncertainty exactly, as a sigma-point dimension."""
    gravity: float = flight.GRAVITY
    """Downward acceleration (m/s^2): 9.81 less the foam ball's buoyancy, 9.490."""
    accel_noise: float = 0.002
    """Spectral density (m^2/s^3) of white acceleration on each axis: spin (Magnus),
    gusts, the drone's drift."""
    ball_radius_m: float = flight.BALL_RADIUS_M
    """Ball radius (m): apparent radius r = f R / Z, f = (fx + fy) / 2."""
    sigma_uv_px: float = 1.0
    """Default standard deviation (px) of the detected centre, u and v, when a detection
    brings none."""
    sigma_r_px: float = 0.5
    """Default standard deviation (px) of the detected apparent radius."""
    init_speed_mps: float = 5.0
    """Prior speed (m/s) of a new track, towards the drone origin."""
    init_speed_std_mps: float = 3.0
    """Prior spread (m/s) of a new track's velocity, each axis."""
    gate_chi2: float = 16.27
    """Gate on the squared Mahalanobis distance of a detection (3 dof; 16.27: p = 0.999)."""
    use_motion: bool = True
    """Take in a detection's image velocity (``BallDetection.du``, ``dv``) where it has
    one: a second update after its centre and radius, of each model."""
    motion_gate_chi2: float = 13.82
    """Gate of that update (2 dof; 13.82: p = 0.999): an image velocity the track
    cannot have is left out (the centre and radius stay taken in)."""
    motion_mode_evidence: bool = True
    """The image velocity's likelihood under each model (free flight, hand) weighs the
    hand's probability as the centre's and radius' do (the interacting multiple model's
    update, per measurement): a ball that has left the hand moves as free flight
    predicts within a few px/s. False: it corrects the two models' states only. On the
    held-out throws 211 / 93 -> 186 / 83 mm / ms (docs/tracker.md)."""
    sigma_motion_pxps: float = 5.0
    """Default standard deviation (px/s, each axis) of a detection's image velocity when
    it brings none (``BallDetection.sigma_d`` None): the refined detections' rule at a
    typical 400 px/s (3 px/s + 0.5 % of the speed)."""
    max_rejects: int = 3
    """Gated-out detections in a row that end a track (the last one starts a new one)."""
    max_coast_s: float = 1.0
    """Longest time (s) a track coasts without an update before it ends. Without a
    barrier the ball leaves the event camera's 70 deg view a median 346 ms (90th
    percentile 747 ms) before it crosses the drone's plane (docs/simulator.md): the track
    must carry it there."""
    pass_margin_m: float = 0.3
    """A track ends when the ball is this far (m) behind the drone's plane (x < -margin)."""
    max_position_std_m: float = 1.0
    """A track ends when sqrt(trace) of its position covariance exceeds this (m)."""
    horizon_s: float = 1.0
    """How far ahead (s) a crossing is looked for; beyond, the closest approach within it."""
    min_approach_mps: float = 0.1
    """A ball approaching the plane slower than this (m/s) gets the closest approach.
    Sigma points are clipped to it (a very uncertain velocity: a very large covariance)."""
    crossing_step_s: float = 0.25
    """Flight time (s) per RK4 step of the crossing (1 to 8 steps: errors < 0.15 mm and
    0.03 ms on flights of up to 1 s, test/track/test_flight.py)."""

    output_sigma_scale: tuple[float, float, float] = (0.81, 0.95, 1.01)
    """Factors on the reported standard deviations of y, z and TTC (the collision
    point's covariance scaled as diag(sy, sz) C diag(sy, sz)): a calibration, fitted on
    held-out throws (the val split and a calibration set of 60 more throws in the same
    rooms, 71 recordings with a track, wind-ups included; the shipped events-only
    detector, refined detections; windows in flight beyond 0.5 m with a prediction),
    where the unscaled 1-sigma intervals held 78 %, 69 % and 67 % of the true values:
    each factor is the 68.3 % quantile of |error| / SD there (tools/calibrate_tracker.py).
    (1, 1, 1): the filter's own uncertainty. docs/tracker.md."""
    output_correlation_scale: float = 0.0
    """Factor (0 to 1) on the reported collision point's y-z correlation: the covariance's
    off-diagonal times this, after ``output_sigma_scale`` (1: the filter's correlation; 0:
    none, an ellipse with its axes along y and z). A calibration of the 68 % ellipse's
    shape, fitted on the same held-out windows after the three factors: the largest factor
    (in steps of 0.05) whose ellipse holds the share of the true points nearest 68.3 %
    (tools/calibrate_tracker.py). 0: there, the filter's correlation (|rho| > 0.5 in 45 %
    of the windows, a thin ellipse) held 64 %, none 68 %; the errors correlate far less
    than the filter believes. docs/tracker.md."""

    hand_prior: float = 0.8
    """Probability that a new track's ball is still in the thrower's hand (the wind-up:
    accelerated by the hand, not yet in free flight). 0: no hand model, every track is
    taken as free flight from its first detection. This value, hand_accel_noise,
    hand_speed_std_mps and hand_release_s were chosen on held-out throws (val and the
    calibration set, their wind-ups included; docs/tracker.md)."""
    hand_accel_noise: float = 60.0
    """Spectral density (m^2/s^3) of the hand's white acceleration (no gravity: the hand
    carries the ball): a wind-up reaches 3-8 m/s in 0.12-0.25 s."""
    hand_speed_std_mps: float = 2.0
    """Prior spread (m/s) of the velocity of a ball in the hand, each axis, about rest."""
    hand_release_s: float = 0.6
    """Mean time (s) a ball in the hand stays there: the chance of the release in a step
    of dt is 1 - exp(-dt / hand_release_s). A ball in free flight never goes back."""
    hand_threshold: float = 0.5
    """State ``'in_hand'`` (no collision prediction) while the hand's probability is
    above this (0.5: the likelier of the two), and until a detection has taken it below
    (coasting alone, the probability decays by the chance of a release, not by evidence)."""
    aim_std_m: float = 0.75
    """The thrower's aim (m): once per track, at the first update with free flight the
    likelier and approaching, the crossing of the drone's plane is taken as measured at
    the drone origin with this standard deviation in y and z: a thrown object is aimed at
    the drone. It decides the tracks that the detections alone leave open (a lob seen for
    a few windows, rising out of the view, whose speed towards the drone the ball's size
    barely shows yet). 0.75: the half-width of the real set's barrier, which its throws
    were aimed at (the simulator's crossings: within +-0.75 m but for its 10 % of
    misses). 0: off."""
    hand_drop_p: float = 1e-3
    """The hand model is dropped for the rest of the track once its probability falls
    below this: from then on the track is the free-flight filter alone (as with
    ``hand_prior`` 0)."""

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        scale = self.output_sigma_scale
        if not (isinstance(scale, tuple) and len(scale) == 3 and all(
                isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in scale)):
            raise ConfigError(f'output_sigma_scale {scale!r} must be three positive numbers')
        corr = self.output_correlation_scale
        if not (isinstance(corr, int | float) and not isinstance(corr, bool)
                and 0.0 <= corr <= 1.0):
            raise ConfigError(f'output_correlation_scale {corr!r} must be a number from 0 to 1')
        positive = ('ball_radius_m', 'sigma_uv_px', 'sigma_r_px', 'init_speed_std_mps',
                    'gate_chi2', 'motion_gate_chi2', 'sigma_motion_pxps', 'max_coast_s',
                    'max_position_std_m', 'horizon_s', 'min_approach_mps', 'crossing_step_s',
                    'gravity', 'drag_noise_s')
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f'{name} {value!r} must be a positive number')
        for name in ('drag_k', 'drag_k_std', 'accel_noise', 'init_speed_mps', 'pass_margin_m',
                     'aim_std_m'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f'{name} {value!r} must be a non-negative number')
        for name in ('use_motion', 'motion_mode_evidence'):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f'{name} {getattr(self, name)!r} must be True or False')
        if isinstance(self.max_rejects, bool) or not isinstance(self.max_rejects, int) \
                or self.max_rejects < 1:
            raise ConfigError(f'max_rejects {self.max_rejects!r} must be an integer >= 1')
        for name in ('hand_prior', 'hand_threshold', 'hand_drop_p'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value < 1.0):
                raise ConfigError(f'{name} {value!r} must be a number in [0, 1)')
        for name in ('hand_accel_noise', 'hand_release_s', 'hand_speed_std_mps'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f'{name} {value!r} must be a positive number')


@dataclass(frozen=True)
class BallDetection:
    """The ball in one window: centre (u, v) and apparent radius r, sensor px (full
    resolution, sub-pixel), each with a standard deviation (px; None: the tracker's
    defaults ``sigma_uv_px``, ``sigma_r_px``); optionally the centre's image velocity
    (``du``, ``dv`` px/s at the detection's time, standard deviation ``sigma_d`` px/s on
    each axis; None: not measured)."""

    u: float
    v: float
    r: float
    sigma_u: float | None = None
    sigma_v: float | None = None
    sigma_r: float | None = None
    du: float | None = None
    dv: float | None = None
    sigma_d: float | None = None


@dataclass(frozen=True, eq=False)
class TrackEstimate:
    """The tracker's output for one window.

    ``y_m``, ``z_m``: collision point in base_link (m): on the plane x = 0 for ``case ==
    'crossing'``, the y and z of the closest approach for ``'closest'`` (its x is
    ``x_m``);
    ``ttc_s``: time to collision (s, from the step's ``t_ref_s``; negative just after
    the ball has passed the plane); ``cov_yz`` (2, 2) m^2 and ``ttc_std_s`` their
    uncertainty. NaN (and ``case == ''``) in state ``'no_ball'``.
    """

    state: str
    t_s: float
    """Time (s) the TTC is counted from (the step's ``t_ref_s``)."""
    y_m: float
    z_m: float
    ttc_s: float
    cov_yz: np.ndarray
    ttc_std_s: float
    case: str
    """``'crossing'`` or ``'closest'`` (the label rule's cases), ``''`` without a track."""
    n_updates: int
    """Detections taken in by the track (its first included)."""
    windows_since_update: int
    """Steps since the last taken detection (0: updated in this one)."""
    x_m: float = 0.0
    """x of the point (m, base_link): 0 for a crossing, the closest approach's (in front
    of the drone: > 0), NaN without a prediction."""


@dataclass
class TrackerStats:
    """Counters of a tracker since it was made (never reset by :meth:`BallTracker.reset`)."""

    windows: int = 0
    detections: int = 0
    updates: int = 0
    """Detections taken in by an update (a track's first one starts it: ``tracks``)."""
    rejected: int = 0
    """Detections gated out (or of a ball the camera cannot see: behind its plane)."""
    tracks: int = 0
    """Tracks started (a detection without a track)."""
    ended_passed: int = 0
    """The ball more than ``pass_margin_m`` behind the drone's plane."""
    ended_lost: int = 0
    """Coasted longer than ``max_coast_s``."""
    ended_uncertain: int = 0
    """Position covariance beyond ``max_position_std_m``."""
    ended_rejects: int = 0
    """``max_rejects`` gated-out detections in a row."""
    motion_rejected: int = 0
    """Image velocities of taken detections gated out (``motion_gate_chi2``), per model."""
    resets: int = 0
    """Tracks dropped by :meth:`BallTracker.reset`."""
    restarts: int = 0
    """Stamps that went backwards (a restarted stream): the track was dropped."""


def scaled_uncertainty(cov_yz: np.ndarray, ttc_std: Any, scale: tuple[float, float, float],
                       correlation: float = 1.0) -> tuple[np.ndarray, Any]:
    """``cov_yz`` (..., 2, 2) and ``ttc_std`` (...) with the standard deviations of y, z and
    TTC multiplied by ``scale`` (:attr:`TrackerConfig.output_sigma_scale`) and the y-z
    correlation by ``correlation`` (:attr:`TrackerConfig.output_correlation_scale`): the
    covariance as diag(sy, sz) C diag(sy, sz), its off-diagonal times ``correlation``."""
    sy, sz, st = scale
    off = sy * sz * correlation
    return cov_yz * np.array([[sy * sy, off], [off, sz * sz]]), ttc_std * st


def _inv3(s: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite 3 x 3 matrix (adjugate: no LAPACK call)."""
    (a, b, c), (_, d, e), (_, _, f) = s.tolist()
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * c00 + b * c01 + c * c02
    return np.array([[c00, c01, c02],
                     [c01, a * f - c * c, b * c - a * e],
                     [c02, b * c - a * e, a * d - b * b]]) / det


def _closest_spread(pts: np.ndarray, t: np.ndarray, k: np.ndarray | float, g: float,
                    horizon: float) -> np.ndarray:
    """Closest-approach times of sigma points ``pts`` (6, B) less the centre's (B,), where
    ``t`` (B,), their times within [0, ``horizon``], is clipped at either end. A point still
    approaching at the horizon counts with its closest approach in the ``horizon`` after
    it. A point receding now (``t`` == 0) counts with the instant its straight line at its
    present velocity was closest, -p.v / |v|^2 (its flight extended into the past is not
    the way it came: it came from the hand). The reported time stays clipped; its spread
    is that of the instant, so that sigma points all clipped to the same end do not give
    a TTC standard deviation of 0."""
    times = t.copy()
    now = t <= 0.0
    if now.any():
        p, v = pts[:3, now], pts[3:, now]
        times[now] = np.minimum(
            -np.einsum('ib,ib->b', p, v) / np.maximum(np.einsum('ib,ib->b', v, v), 1e-12), 0.0)
    end = t >= horizon
    if end.any():
        ks = np.broadcast_to(np.asarray(k, np.float64), t.shape)[end]
        after, _ = flight.closest(flight.propagate(pts[:, end], horizon, ks, g), ks, g, horizon)
        times[end] = horizon + after
    return times - times[0]


def _rk4(s: list[float], dt: float, k: float, g: float) -> list[float]:
    """One state (x, y, z, vx, vy, vz) after dt s: RK4 on Python floats (for a single
    flight, several times cheaper than numpy calls), steps of at most _MAX_STEP_S."""
    n = max(1, math.ceil(abs(dt) / _MAX_STEP_S - 1e-9))
    h = dt / n
    x, y, z, vx, vy, vz = s

    def acc(vx: float, vy: float, vz: float) -> tuple[float, float, float]:
        c = -k * math.sqrt(vx * vx + vy * vy + vz * vz)
        return c * vx, c * vy, c * vz - g

    for _ in range(n):
        a1 = acc(vx, vy, vz)
        b = (vx + 0.5 * h * a1[0], vy + 0.5 * h * a1[1], vz + 0.5 * h * a1[2])
        a2 = acc(*b)
        c = (vx + 0.5 * h * a2[0], vy + 0.5 * h * a2[1], vz + 0.5 * h * a2[2])
        a3 = acc(*c)
        d = (vx + h * a3[0], vy + h * a3[1], vz + h * a3[2])
        a4 = acc(*d)
        x += h / 6 * (vx + 2 * (b[0] + c[0]) + d[0])
        y += h / 6 * (vy + 2 * (b[1] + c[1]) + d[1])
        z += h / 6 * (vz + 2 * (b[2] + c[2]) + d[2])
        vx += h / 6 * (a1[0] + 2 * (a2[0] + a3[0]) + a4[0])
        vy += h / 6 * (a1[1] + 2 * (a2[1] + a3[1]) + a4[1])
        vz += h / 6 * (a1[2] + 2 * (a2[2] + a3[2]) + a4[2])
    return [x, y, z, vx, vy, vz]


class BallTracker:
    """The ball's state across windows (module doc). One :meth:`step` per window.

    Args:
        config: parameters (validated here).
        camera: the event camera's intrinsics and mounting (default: the simulator's).

    Raises:
        ConfigError: an invalid config.
    """

    def __init__(self, config: TrackerConfig | None = None,
                 camera: CameraModel | None = None) -> None:
        self.config = config or TrackerConfig()
        self.config.validate()
        self._use_camera(camera or CameraModel())
        self._stats = TrackerStats()
        self._last_t: float | None = None
        # k of the 15 sigma points (6 state dimensions and k): moved in the last two
        self._k_sigma = np.full(15, self.config.drag_k)
        self._k_sigma[13] += _UT_SPREAD * self.config.drag_k_std
        self._k_sigma[14] -= _UT_SPREAD * self.config.drag_k_std
        self._clear()

    # -- state --------------------------------------------------------------------------

    def _clear(self) -> None:
        self._x = np.zeros(6)
        self._p = np.zeros((6, 6))
        self._t = math.nan
        self._active = False
        self._n_updates = 0
        self._since_update = 0
        self._t_update = math.nan
        self._rejects = 0
        # the hand model (TrackerConfig.hand_prior): its state, covariance, probability
        self._xh = np.zeros(6)
        self._ph = np.zeros((6, 6))
        self._mu_h = 0.0
        self._flying = False  # free flight seen to be the likelier after a detection
        self._aimed = False  # the aim taken in (_aim)

    def _use_camera(self, camera: CameraModel) -> None:
        self.camera = camera
        self._rot = camera.rotation()  # p_base = R p_opt + c
        self._rot_t = np.ascontiguousarray(self._rot.T)
        self._origin = np.asarray(camera.position, dtype=np.float64)
        self._f = 0.5 * (camera.fx + camera.fy)  # of the apparent radius

    def set_camera(self, camera: CameraModel) -> None:
        """Project through ``camera`` from now on (a published geometry replacing the
        parameters'); the track is dropped (:meth:`reset`): its state was estimated
        through the old camera."""
        self.reset()
        self._use_camera(camera)

    def reset(self) -> None:
        """Drop the track (a stream restart); the next detection starts a new one."""
        if self._active:
            self._stats.resets += 1
        self._clear()
        self._last_t = None

    @property
    def state(self) -> str:
        """``'no_ball'``, ``'in_hand'``, ``'tracking'`` or ``'coasting'`` after the last step."""
        if not self._active:
            return NO_BALL
        if self._mu_h > self.config.hand_threshold or not self._flying:
            return IN_HAND
        return TRACKING if self._since_update == 0 else COASTING

    @property
    def hand_probability(self) -> float:
        """Probability that the tracked ball is still in the hand (0 without a track, or
        once the hand model was dropped)."""
        return self._mu_h if self._active else 0.0

    @property
    def mean(self) -> np.ndarray:
        """State estimate (6,): x, y, z (m), vx, vy, vz (m/s) in base_link (a copy)."""
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """State covariance (6, 6) (a copy)."""
        return self._p.copy()

    @property
    def stats(self) -> TrackerStats:
        """A snapshot of the counters."""
        return dataclasses.replace(self._stats)

    # -- one window ---------------------------------------------------------------------

    def step(self, t_s: float, detection: BallDetection | None,
             t_ref_s: float | None = None) -> TrackEstimate:
        """Advance the track to ``t_s`` (s, the time the detection refers to, e.g. the
        window's middle), take in ``detection`` (None: none in this window) and predict
        the collision; TTC is counted from ``t_ref_s`` (s, default ``t_s``; the window's
        end for the labels' TTC).

        Raises:
            WindowError: a non-finite time, or a detection with a non-finite value, a
                radius or standard deviation that is not positive.
        """
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise WindowError(f'step time {t_s!r} s is not finite')
        t_ref = t_s if t_ref_s is None else float(t_ref_s)
        if not math.isfinite(t_ref):
            raise WindowError(f'reference time {t_ref_s!r} s is not finite')
        z, sig = self._measurement(detection)
        motion = self._motion_measurement(detection) if z is not None else None
        st = self._stats
        st.windows += 1
        if self._last_t is not None and t_s < self._last_t:
            st.restarts += 1
            self._clear()
        self._last_t = t_s
        if z is not None:
            st.detections += 1
        used = False
        if self._active and t_s - self._t_update > self.config.max_coast_s + _EPS_S:
            st.ended_lost += 1  # a gap in the stream: no need to fly it
            self._clear()
        if self._active:
            self._predict(t_s)
            self._since_update += 1
            if z is not None and sig is not None:
                used = self._update(z, sig, motion)
                if used:
                    self._since_update = 0
                    self._n_updates += 1
                    self._t_update = t_s
                    self._rejects = 0
                    st.updates += 1
                    if self._mu_h <= self.config.hand_threshold and (
                            self._flying or self._x[3] <= self.config.min_approach_mps):
                        self._flying = True  # (not a first free flight away from the drone)
                        if not self._aimed:  # after a detection beyond the first
                            self._aimed = self._aim()
                else:
                    st.rejected += 1
                    self._rejects += 1
            self._end_if_done()
        if not self._active and not used and z is not None and sig is not None:
            self._start(t_s, z, sig)
        return self._estimate(t_ref)

    def _measurement(self, det: BallDetection | None
                     ) -> tuple[np.ndarray | None, np.ndarray | None]:
        if det is None:
            return None, None
        cfg = self.config
        z = (float(det.u), float(det.v), float(det.r))
        sig = (cfg.sigma_uv_px if det.sigma_u is None else float(det.sigma_u),
               cfg.sigma_uv_px if det.sigma_v is None else float(det.sigma_v),
               cfg.sigma_r_px if det.sigma_r is None else float(det.sigma_r))
        if not all(math.isfinite(c) for c in z + sig):
            raise WindowError(f'detection {det!r} has a non-finite value')
        if not z[2] > 0:
            raise WindowError(f'detection radius {z[2]!r} px must be positive')
        if not min(sig) > 0:
            raise WindowError(f'detection standard deviations {sig!r} px must be positive')
        return np.array(z), np.array(sig)

    def _start(self, t_s: float, z: np.ndarray, sig: np.ndarray) -> None:
        """A new track from one detection: position by inverse projection (depth from
        size), velocity prior towards the drone origin."""
        cfg, cam = self.config, self.camera
        u, v, r = z.tolist()
        depth = self._f * cfg.ball_radius_m / r
        px, py = depth * (u - cam.cx) / cam.fx, depth * (v - cam.cy) / cam.fy
        # d(X, Y, Z)/d(u, v, r) in the optical frame
        jac = np.array([[depth / cam.fx, 0.0, -px / r],
                        [0.0, depth / cam.fy, -py / r],
                        [0.0, 0.0, -depth / r]])
        g = self._rot @ jac
        pos = self._rot @ np.array([px, py, depth]) + self._origin
        x = np.empty(6)
        x[:3] = pos
        x[3:] = -cfg.init_speed_mps * pos / max(float(np.linalg.norm(pos)), 1e-9)
        p = np.zeros((6, 6))
        p[:3, :3] = (g * (sig * sig)) @ g.T
        p[3:, 3:] = np.eye(3) * cfg.init_speed_std_mps**2
        self._x, self._p, self._t = x, p, t_s
        self._mu_h = float(cfg.hand_prior)
        if self._mu_h > 0.0:  # the same position, the velocity about rest
            self._xh = x.copy()
            self._xh[3:] = 0.0
            self._ph = p.copy()
            self._ph[3:, 3:] = np.eye(3) * cfg.hand_speed_std_mps**2
        self._active = True
        self._flying = self._mu_h <= cfg.hand_threshold
        self._n_updates = 1
        self._since_update = 0
        self._t_update = t_s
        self._rejects = 0
        self._stats.tracks += 1

    def _predict(self, t_s: float) -> None:
        """Both models to ``t_s``: the hand's probability after the chance of a release
        in dt, the free flight's prior mixed with the hand's (an IMM's interaction step,
        module doc), then each flown by its own model."""
        dt = t_s - self._t
        if dt == 0.0:
            return
        if self._mu_h > 0.0:
            cfg = self.config
            release = self._mu_h * -math.expm1(-abs(dt) / cfg.hand_release_s)
            free = 1.0 - self._mu_h  # the free flight's probability, before mixing
            c_free = free + release
            w = release / c_free  # of the hand in the free flight's prior
            x0 = (1.0 - w) * self._x + w * self._xh
            d_f, d_h = self._x - x0, self._xh - x0
            self._p = ((1.0 - w) * (self._p + np.outer(d_f, d_f))
                       + w * (self._ph + np.outer(d_h, d_h)))
            self._x = x0
            self._mu_h = 1.0 - c_free
            self._xh, self._ph = self._predict_hand(self._xh, self._ph, dt)
        self._predict_free(dt)
        self._t = t_s

    def _predict_hand(self, x: np.ndarray, p: np.ndarray, dt: float
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The hand's model: constant velocity, white acceleration of spectral density
        ``hand_accel_noise`` (no gravity, no drag: the hand carries the ball)."""
        q_a = self.config.hand_accel_noise
        a = abs(dt)
        x = x.copy()
        x[:3] += dt * x[3:]
        phi = _EYE6.copy()
        phi[:3, 3:] = dt * _EYE3
        q = np.empty((6, 6))
        q[:3, :3] = (q_a * a * a * a / 3) * _EYE3
        q[:3, 3:] = q[3:, :3] = (q_a * a * a / 2) * _EYE3
        q[3:, 3:] = (q_a * a) * _EYE3
        return x, phi @ p @ phi.T + q

    def _predict_free(self, dt: float) -> None:
        """Free flight: mean by RK4 over dt; covariance through Phi = d(state)/d(state) to
        second order in dt of the drag's Jacobian, plus the process noise (module doc).

        With J = d(-k |v| v)/dv = -k (|v| I + v v^T / |v|) and J^2 = k^2 (|v|^2 I +
        3 v v^T), every 3 x 3 block is a I + b v v^T:
        Phi = [[I, dt I + dt^2/2 J], [0, I + dt J + dt^2/2 J^2]]; noise spectral density
        M = accel_noise I + drag_k_std^2 |v|^2 drag_noise_s v v^T, Q = [[dt^3/3 M,
        dt^2/2 M], [dt^2/2 M, dt M]].
        """
        cfg = self.config
        k, g = cfg.drag_k, cfg.gravity
        x = self._x.tolist()
        v = self._x[3:]
        s2 = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
        s = math.sqrt(s2)
        ks, k_s = k * s, (k / s if s > 0.0 else 0.0)
        h2 = 0.5 * dt * dt
        qv = cfg.drag_k_std * cfg.drag_k_std * s2 * cfg.drag_noise_s
        a = abs(dt)
        c3, c2 = a * a * a / 3, a * a / 2
        qa = cfg.accel_noise
        coef = np.array([
            [dt - h2 * ks, 1.0 - dt * ks + h2 * ks * ks, c3 * qa, c2 * qa, a * qa],
            [-h2 * k_s, -dt * k_s + 3.0 * h2 * k * k, c3 * qv, c2 * qv, a * qv],
        ])
        blocks = coef[0, :, None, None] * _EYE3 + coef[1, :, None, None] * np.outer(v, v)
        phi = _EYE6.copy()
        phi[:3, 3:] = blocks[0]
        phi[3:, 3:] = blocks[1]
        q = np.empty((6, 6))
        q[:3, :3] = blocks[2]
        q[:3, 3:] = q[3:, :3] = blocks[3]
        q[3:, 3:] = blocks[4]
        self._x = np.array(_rk4(x, dt, k, g))
        self._p = phi @ self._p @ phi.T + q

    def _motion_measurement(self, det: BallDetection | None
                            ) -> tuple[np.ndarray, float] | None:
        """(du, dv) px/s and its SD of ``det``; None without one (or ``use_motion`` off)."""
        if det is None or det.du is None or det.dv is None or not self.config.use_motion:
            return None
        rate = np.array([float(det.du), float(det.dv)])
        sd = self.config.sigma_motion_pxps if det.sigma_d is None else float(det.sigma_d)
        if not (np.isfinite(rate).all() and math.isfinite(sd)):
            raise WindowError(f'detection {det!r} has a non-finite image velocity')
        if not sd > 0:
            raise WindowError(f'detection image velocity SD {sd!r} px/s must be positive')
        return rate, sd

    def _observe_motion(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """h (2,) = (du, dv) px/s of the centre of a ball of state x (base_link: m, m/s)
        and dh/dx (2, 6); None for a ball (nearly) on or behind the camera's plane."""
        cam = self.camera
        px, py, depth = (self._rot_t @ (x[:3] - self._origin)).tolist()
        if depth < _MIN_DEPTH_M:
            return None
        vx, vy, vz = (self._rot_t @ x[3:]).tolist()
        iz = 1.0 / depth
        fx, fy = cam.fx, cam.fy
        h = np.array([fx * (vx - px * vz * iz) * iz, fy * (vy - py * vz * iz) * iz])
        # d/d(X, Y, Z) and d/d(vX, vY, vZ) in the optical frame
        d_pos = np.array([[-fx * vz * iz * iz, 0.0, fx * iz * iz * (2.0 * px * vz * iz - vx)],
                          [0.0, -fy * vz * iz * iz, fy * iz * iz * (2.0 * py * vz * iz - vy)]])
        d_vel = np.array([[fx * iz, 0.0, -fx * px * iz * iz],
                          [0.0, fy * iz, -fy * py * iz * iz]])
        return h, np.hstack((d_pos @ self._rot_t, d_vel @ self._rot_t))

    def _correct_motion(self, x: np.ndarray, p: np.ndarray, rate: np.ndarray, sd: float
                        ) -> tuple[np.ndarray, np.ndarray, float]:
        """EKF correction of (x, p) by an image velocity, and the innovation's
        log-likelihood -(nis + log det S) / 2 (NaN when the ball cannot be projected);
        (x, p) unchanged then, or when the innovation is beyond ``motion_gate_chi2`` (its
        likelihood still returned: an image velocity the model cannot have is evidence
        against it)."""
        obs = self._observe_motion(x)
        if obs is None:
            return x, p, math.nan
        h, jac = obs
        pht = p @ jac.T  # (6, 2)
        s_mat = jac @ pht
        s_mat[0, 0] += sd * sd
        s_mat[1, 1] += sd * sd
        det = s_mat[0, 0] * s_mat[1, 1] - s_mat[0, 1] * s_mat[1, 0]
        if not det > 0:
            return x, p, math.nan
        s_inv = np.array([[s_mat[1, 1], -s_mat[0, 1]], [-s_mat[1, 0], s_mat[0, 0]]]) / det
        nu = rate - h
        nis = float(nu @ s_inv @ nu)
        like = -0.5 * (nis + math.log(det))
        if nis > self.config.motion_gate_chi2:
            self._stats.motion_rejected += 1
            return x, p, like
        gain = pht @ s_inv
        p_new = p - gain @ pht.T
        return x + gain @ nu, 0.5 * (p_new + p_new.T), like

    def _observe(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
        """h (3,) = (u, v, r) px of a ball at pos (base_link, m), dh/dpos (3, 3) and its
        depth Z (m); None for a ball (nearly) on or behind the camera's plane."""
        cam = self.camera
        px, py, depth = (self._rot_t @ (pos - self._origin)).tolist()
        if depth < _MIN_DEPTH_M:
            return None
        iz = 1.0 / depth
        fx, fy = cam.fx, cam.fy
        u, v, r = fx * px * iz, fy * py * iz, self._f * self.config.ball_radius_m * iz
        both = np.array([[u + cam.cx, v + cam.cy, r],
                         [fx * iz, 0.0, -u * iz],
                         [0.0, fy * iz, -v * iz],
                         [0.0, 0.0, -r * iz]])
        return both[0], both[1:] @ self._rot_t, depth

    def _update(self, z: np.ndarray, sig: np.ndarray,
                motion: tuple[np.ndarray, float] | None = None) -> bool:
        """Gated update of the free flight (and of the hand, while it is modelled); True
        if the detection was taken in. With the hand: the detection is gated out only
        when both models gate it out; each model is corrected, and the hand's
        probability follows the two innovations' likelihoods. Then ``motion`` (the
        detection's image velocity and its SD), when given, corrects each model again,
        and (``motion_mode_evidence``) the hand's probability follows its likelihoods too."""
        used = self._update_position(z, sig)
        if used and motion is not None:
            self._x, self._p, lf = self._correct_motion(self._x, self._p, *motion)
            if self._mu_h > 0.0:
                self._xh, self._ph, lh = self._correct_motion(self._xh, self._ph, *motion)
                if self.config.motion_mode_evidence and math.isfinite(lf + lh):
                    self._weigh_models(lf, lh)
        return used

    def _update_position(self, z: np.ndarray, sig: np.ndarray) -> bool:
        gate = self.config.gate_chi2
        if self._mu_h <= 0.0:
            out = self._correct(self._x, self._p, z, sig, gate)
            if out is None:
                return False
            self._x, self._p = out[0], out[1]
            return True
        free = self._correct(self._x, self._p, z, sig, math.inf, with_likelihood=True)
        hand = self._correct(self._xh, self._ph, z, sig, math.inf, with_likelihood=True)
        if free is None or hand is None or min(free[2], hand[2]) > gate:
            return False
        self._x, self._p = free[0], free[1]
        self._xh, self._ph = hand[0], hand[1]
        self._weigh_models(-0.5 * (free[2] + free[3]), -0.5 * (hand[2] + hand[3]))
        return True

    def _weigh_models(self, log_free: float, log_hand: float) -> None:
        """The hand's probability after an innovation of log-likelihood ``log_free`` under
        the free flight and ``log_hand`` under the hand (-(nis + log det S) / 2); the hand
        model dropped below ``hand_drop_p``."""
        top = max(log_free, log_hand)
        wf = (1.0 - self._mu_h) * math.exp(log_free - top)
        wh = self._mu_h * math.exp(log_hand - top)
        self._mu_h = wh / (wf + wh)
        if self._mu_h < self.config.hand_drop_p:
            self._mu_h = 0.0

    def _correct(self, x_pred: np.ndarray, p_pred: np.ndarray, z: np.ndarray,
                 sig: np.ndarray, gate: float, with_likelihood: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """Gated, iterated EKF correction of (x_pred, p_pred) by one detection: (x, p,
        the innovation's squared Mahalanobis distance, log det of its covariance (NaN
        unless ``with_likelihood``)); None if the ball cannot be projected or the
        distance exceeds ``gate``.

        The gate is on the innovation at the prediction. The update is relinearised at
        its own result (Gauss-Newton on the posterior, at most _MAX_ITER times) while the
        projection's second-order term over the correction, ~ fx |dp|^2 / Z^2 px, is
        above a tenth of the smallest sigma: precise detections after a poor prior
        (a new track's velocity) would otherwise leave the estimate many sigmas off.
        """
        obs = self._observe(x_pred[:3])
        if obs is None:
            return None
        r_meas = np.diag(sig * sig)
        nis = log_det = math.nan
        limit = 0.1 * float(sig.min()) / max(self.camera.fx, self.camera.fy)
        x_i = x_pred
        for it in range(_MAX_ITER):
            h, hp, depth = obs
            pht = p_pred[:, :3] @ hp.T  # (6, 3)
            s_mat = hp @ pht[:3] + r_meas
            s_inv = _inv3(s_mat)
            nu = z - h
            if it == 0:
                nis = float(nu @ s_inv @ nu)
                if nis > gate:
                    return None
                if with_likelihood:
                    log_det = math.log(max(float(np.linalg.det(s_mat)), 1e-300))
            else:
                nu -= hp @ (x_pred[:3] - x_i[:3])
            gain = pht @ s_inv
            x_new = x_pred + gain @ nu
            dp = x_new[:3] - x_i[:3]
            x_i = x_new
            if float(dp @ dp) <= limit * depth * depth:
                break
            step = self._observe(x_i[:3])
            if step is None:
                break
            obs = step
        p = p_pred - gain @ pht.T
        return x_i, 0.5 * (p + p.T), nis, log_det

    def _end_if_done(self) -> None:
        cfg, st = self.config, self._stats
        if self._x[0] < -cfg.pass_margin_m:
            st.ended_passed += 1
        elif math.sqrt(max(float(np.trace(self._p[:3, :3])), 0.0)) > cfg.max_position_std_m:
            st.ended_uncertain += 1
        elif self._rejects >= cfg.max_rejects:
            st.ended_rejects += 1
        else:
            return
        self._clear()

    def _aim(self) -> bool:
        """The thrower's aim (module doc): the crossing of the drone's plane taken as
        measured at the drone origin, standard deviation ``aim_std_m`` in y and z (an
        iterated EKF update of the free flight). False: not taken, the flight does not
        approach the plane (the next update tries again)."""
        cfg = self.config
        s = cfg.aim_std_m
        if not s > 0.0:
            return True
        x0, p0 = self._x, self._p
        x = x0.copy()
        eps = 1e-3
        steps_eye = np.eye(6) * eps
        gain = jac = None
        for _ in range(4):
            if not x[3] < -cfg.min_approach_mps or x[0] <= 0.0:
                if gain is None:
                    return False
                break
            pts = np.repeat(x[:, None], 13, axis=1)
            pts[:, 1:7] += steps_eye
            pts[:, 7:13] -= steps_eye
            q = self._to_plane(pts, cfg.drag_k)
            h = q[1:3, 0]
            jac = (q[1:3, 1:7] - q[1:3, 7:13]) / (2 * eps)
            cov = jac @ p0 @ jac.T + np.eye(2) * (s * s)
            gain = p0 @ jac.T @ np.linalg.inv(cov)
            x_new = x0 + gain @ (-h - jac @ (x0 - x))
            done = float(np.max(np.abs(x_new - x))) < 1e-4
            x = x_new
            if done:
                break
        assert gain is not None and jac is not None
        ikh = _EYE6 - gain @ jac
        self._x = x
        self._p = ikh @ p0 @ ikh.T + gain @ (np.eye(2) * (s * s)) @ gain.T
        return True

    # -- collision ----------------------------------------------------------------------

    def _sigma_points(self) -> np.ndarray:
        """(6, 15): the mean, the mean +- sqrt(3) times each column of chol(P), and the
        mean twice more (the last two move k instead: self._k_sigma)."""
        try:
            root = np.linalg.cholesky(self._p)
        except np.linalg.LinAlgError:
            w, vec = np.linalg.eigh(self._p)
            root = vec * np.sqrt(np.clip(w, 0.0, None))
        root *= _UT_SPREAD
        pts = np.empty((6, 15))
        pts[:] = self._x[:, None]
        pts[:, 1:7] += root
        pts[:, 7:13] -= root
        return pts

    def _to_plane(self, pts: np.ndarray, k: np.ndarray | float) -> np.ndarray:
        """:func:`flight.crossing` of the flights ``pts`` (6, B), whose first column must
        approach the plane: the others' vx clipped to ``min_approach_mps``, RK4 steps of
        about ``crossing_step_s`` of the first's flight time (1 to 8)."""
        cfg = self.config
        steps = min(8, max(1, math.ceil(abs(pts[0, 0] / pts[3, 0]) / cfg.crossing_step_s)))
        approach = pts.copy()
        np.minimum(approach[3], -cfg.min_approach_mps, out=approach[3])
        return flight.crossing(approach, k, cfg.gravity, steps)

    def _collision(self) -> tuple[str, float, float, float, float, np.ndarray, float]:
        """(case, x m, y m, z m, t s from the state's time, cov_yz (2, 2) m^2, t std s) of
        the active track by the label rule (module doc); x is 0 for a crossing."""
        cfg = self.config
        k, g = self._k_sigma, cfg.gravity
        pts = self._sigma_points()
        x0, vx0 = self._x[0], self._x[3]
        # |vx| only falls under drag: x0 / |vx0| bounds the crossing time from below.
        crosses = vx0 < -cfg.min_approach_mps and x0 < -vx0 * cfg.horizon_s
        if crosses:
            q = self._to_plane(pts, k)
            crosses = q[0, 0] <= cfg.horizon_s
            out = q[:3]
            vx_end = -q[3, 0]
        x_point = 0.0
        if not crosses:
            t, pos = flight.closest(pts, k, g, cfg.horizon_s)
            out = np.vstack((t, pos[1:]))
            x_point = float(pos[0, 0])
        dev = out[:, 1:] - out[:, :1]  # about the centre point: the reported prediction
        if not crosses:
            dev[0] = _closest_spread(pts, out[0], k, g, cfg.horizon_s)[1:]
        cov = (dev @ dev.T) * (0.5 / _UT_SPREAD**2)
        t0, y0, z0 = out[:, 0].tolist()
        ahead = max(t0, 0.0)
        extra = cfg.accel_noise * ahead * ahead * ahead / 3
        var_t = cov[0, 0]
        if crosses:  # the along-track part of the future white acceleration
            var_t += extra / (vx_end * vx_end)
        cov_yz = cov[1:, 1:]
        cov_yz[0, 0] += extra
        cov_yz[1, 1] += extra
        return (CROSSING if crosses else CLOSEST), x_point, y0, z0, t0, cov_yz, math.sqrt(var_t)

    def _estimate(self, t_ref: float) -> TrackEstimate:
        state = self.state
        if state not in PREDICTING:  # nothing to predict: no track, or no throw yet
            nan = math.nan
            cov = np.full((2, 2), nan)
            cov.flags.writeable = False
            n, since = (0, 0) if state == NO_BALL else (self._n_updates, self._since_update)
            return TrackEstimate(state, t_ref, nan, nan, nan, cov, nan, '', n, since, nan)
        case, x, y, z, t_c, cov, t_std = self._collision()
        scale, corr = self.config.output_sigma_scale, self.config.output_correlation_scale
        if scale != (1.0, 1.0, 1.0) or corr != 1.0:
            cov, t_std = scaled_uncertainty(cov, t_std, scale, corr)
        cov.flags.writeable = False
        return TrackEstimate(state, t_ref, y, z, t_c - (t_ref - self._t), cov, t_std,
                             case, self._n_updates, self._since_update, x)
