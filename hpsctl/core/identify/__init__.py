"""The vehicle's roll model from pool tests: a decay, an inclining test, a fin excitation. Pure fits.

Each test fits its part of

    I phi'' + c phi' + c2 phi'|phi'| + K sin(phi) = b delta(t - tau) + M

to the roll and roll rate the station estimated from a log (hpsctl.replay
turns a log into them), with K = m g GM:

- *decay* (held at 10-15 deg in still water and released, fins neutral):
  K / I and c2 / I from the free response. Still, the fins have no lift, so
  the damping is their cross-flow drag (quadratic); the hull's linear
  damping is too small beside it to be told apart (docs/identify.md shows
  the measurements), so c is taken from the config. With GM known that
  gives I, with I known GM.
- *incline* (a weight w moved a distance d across, in still water): the
  steady heel before and after, GM = w d / (m (tan phi1 - tan phi0)).
- *fin* (a run --excite log at speed): b / I and c / I (the damping at
  speed, the fins' lift included), and the delay, from the response to the
  fins as the servo moved them (its 50 Hz pulses and its slew, hpsctl.core.servo); with I known, b and c.
  The fins' circulatory lift lags the flow (Wagner's function, core.fin_lift), the lift the roll rate
  makes with it: the model is I phi'' + c0 phi' + K phi = W(s) b (delta(t - tau) - k phi'), with W
  from fins.wagner_*, the chord and the speed, and k from the span (LiftLag), both known; c = c0 + b k
  is the damping with the lift settled, as the quasi-steady model's c.

The fits are equation-error regressions (phi'' from the smoothed rate) solved
with instrumental variables: the random moments on the hull (divers, walls)
also move the roll, so the measured roll and rate are correlated with the
equation's error and plain least squares is biased (by 2-10 % here); the
instruments are the model's own noise-free response (to the release, or to
the excitation), which is not. Confidence intervals come from the
instrumental-variable covariance with a Newey-West estimate of the
residual's autocorrelation (the random moment is slow, so neighbouring
residuals are not independent), widened by the t quantile of the
effective number of independent stretches.
"""

from hpsctl.core.identify.decay import QuadraticLaw, Release, find_release, fit_decay
from hpsctl.core.identify.fin import LiftLag, fit_fin, lift_lag_at
from hpsctl.core.identify.incline import Shift, find_shift, fit_incline
from hpsctl.core.identify.motion import Motion, motion_from_rows
from hpsctl.core.identify.results import Curve, Estimate, Identified, TestNeeds, estimate

__all__ = [
    "Curve",
    "Estimate",
    "Identified",
    "LiftLag",
    "Motion",
    "QuadraticLaw",
    "Release",
    "Shift",
    "TestNeeds",
    "estimate",
    "find_release",
    "find_shift",
    "fit_decay",
    "fit_fin",
    "fit_incline",
    "lift_lag_at",
    "motion_from_rows",
]
