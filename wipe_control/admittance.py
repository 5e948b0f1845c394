"""Admittance control along the table normal (paper §V, "Feedback control").

The whole-body trajectory puts the pad on the table surface during the wiping phase; the admittance
law below turns the normal-force error into an offset ``d`` of the pad target along the pad's
outward normal (the wiper frame's z axis, pointing *into* the table while wiping):

    M d̈ + D ḋ + K d = f_ref − f_n                                                 (admittance)

with ``f_n`` the measured normal force the table exerts on the pad (positive when pressing) and
``f_ref`` the setpoint (10 N in the paper). Written for the upward table normal, ``x_c = −d``, this is
the usual ``M ẍ_c + D ẋ_c = f_n − f_ref``. While pressing, ``K = 0``: against a contact of stiffness
``k_e`` the closed loop ``M d̈ + D ḋ + k_e d = f_ref`` settles at ``f_n = f_ref`` with no steady-state
error whatever ``k_e`` is, and before contact the pad descends at ``f_ref / D`` (a gentle search).
Outside the contact phase ``K > 0`` pulls the offset back to zero so the arm returns to the plan.

The law is integrated with backward (implicit) Euler, so the ``M``–``D`` part is stable for any time
step and any damping. Closed over a contact of stiffness ``k_e`` with one sample of delay, the loop
gain per step is about ``k_e·dt / (M/dt + D)``: with the defaults at 250 Hz and the setpoint ramp
it settles without ringing up to ``k_e`` ≈ 3·10⁵ N/m (the simulated pad is ≈ 3·10³ N/m); a stiffer
contact wants more ``D`` (a slower force loop: time constant ≈ D / k_e).

Measurement delay sets D's lower end: in the graph the controller sees joint states and wrench
late (transport, and a busy CPU on a loaded machine). With D = 200 N·s/m (time constant ≈ 67 ms
on the simulated pad) 50 ms of delay made the force loop ring (3–8 N RMS, landing peaks of
24–27 N over the 25 N safety limit); D = 300 holds 10 N within 1.5 N RMS with up to 100 ms of
delay and lands below 13 N, for 0.4–1.2 N RMS without delay (tests/wipe_control/test_pybullet_wipe.py).

The measured force is low-passed at ``force_cutoff_hz`` (5 Hz) for the simulated pad, a damped
sponge: above a few hertz its force follows the pad's velocity (c ẋ, c = 4 × 60 N·s/m) more than
its depth, the loop's gain there is about c / D, and with 30 ms old measurements the unfiltered
loop fell into a 13 Hz limit cycle (0–24 N) in half of the benchmark's plans. The filter's lag is
what a soft contact's slow loop can afford; on a stiff contact (3·10⁴ N/m and up: a rigid tool
on a rigid table) the loop is faster and the filter makes it ring, so there the filter goes off
and D goes up (tests/wipe_control/test_admittance.py has both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AdmittanceGains:
    """Gains and limits of the normal-direction admittance law."""

    mass: float = 1.0
    """M: virtual mass (kg)."""
    damping: float = 300.0
    """D: virtual damping (N·s/m); the approach speed before contact is f_ref / D."""
    stiffness: float = 0.0
    """K while pressing (N/m); 0 gives zero steady-state force error."""
    release_stiffness: float = 2000.0
    """K outside the contact phase (N/m): pulls the offset back to zero with time constant D / K."""
    max_offset: float = 0.03
    """Largest offset into the table (m)."""
    min_offset: float = -0.03
    """Largest offset away from the table (m), a negative number."""
    max_speed: float = 0.05
    """Largest offset rate |ḋ| (m/s)."""
    contact_stiffness: float = 3000.0
    """k_c: the contact's expected stiffness (N/m): while the setpoint ramps the pad moves in at
    ḟ_ref / k_c (feedforward); 0 disables it."""
    force_cutoff_hz: float = 5.0
    """Cut-off of the first-order low-pass on the measured force (Hz); 0 disables it."""

    def __post_init__(self) -> None:
        if not (
            self.mass > 0
            and self.damping >= 0
            and self.stiffness >= 0
            and self.release_stiffness >= 0
            and self.contact_stiffness >= 0
        ):
            raise ValueError(f"admittance gains must be M > 0, D, K, k_c >= 0, got {self}")
        if not self.min_offset <= 0.0 <= self.max_offset:
            raise ValueError(f"need min_offset <= 0 <= max_offset, got {self.min_offset}, {self.max_offset}")
        if not (self.max_speed > 0 and self.force_cutoff_hz >= 0):
            raise ValueError(f"max_speed must be > 0 and force_cutoff_hz >= 0, got {self}")


class NormalAdmittance:
    """The admittance law above, one sample at a time: ``step`` returns the pad offset ``d`` (m)."""

    def __init__(self, gains: AdmittanceGains | None = None) -> None:
        self.gains = gains or AdmittanceGains()
        self.reset()

    def reset(self) -> None:
        """Zero offset, zero rate, filter forgets the past."""
        self.d = 0.0
        self.d_dot = 0.0
        self.f_filtered: float | None = None

    def filter_force(self, f_n: float, dt: float) -> float:
        """First-order low-pass on the measured force (a one-line recursion, kept by hand because
        it runs per sample with a varying dt, which scipy.signal's fixed-rate filters do not)."""
        fc = self.gains.force_cutoff_hz
        if self.f_filtered is None or fc <= 0.0:
            self.f_filtered = float(f_n)
        else:
            beta = dt / (dt + 1.0 / (2.0 * np.pi * fc))
            self.f_filtered += beta * (float(f_n) - self.f_filtered)
        return self.f_filtered

    def step(
        self, f_n: float, f_ref: float, dt: float, pressing: bool, rest: float = 0.0, f_ref_rate: float = 0.0
    ) -> float:
        """Advance by ``dt`` seconds with measured normal force ``f_n`` and setpoint ``f_ref`` (N).

        ``pressing`` selects ``K``: the contact-phase stiffness or the release stiffness; ``rest``
        is the offset (m) that ``K`` pulls towards (the law with ``K (d − rest)``); ``f_ref_rate``
        (N/s) is the setpoint's rate, fed forward while pressing (``contact_stiffness``).
        """
        if not (np.isfinite(f_n) and np.isfinite(f_ref) and np.isfinite(dt) and np.isfinite(f_ref_rate)) or dt < 0.0:
            raise ValueError(
                f"admittance step needs finite inputs and dt >= 0, got f_n={f_n}, f_ref={f_ref}, "
                f"dt={dt}, f_ref_rate={f_ref_rate}"
            )
        if dt == 0.0:
            return self.d
        g = self.gains
        f = self.filter_force(f_n, dt)
        K = g.stiffness if pressing else g.release_stiffness
        # The damping acts on the rate's deviation from the feedforward v_ff = ḟ_ref / k_c:
        # backward Euler of M d̈ + D (ḋ − v_ff) + K (d − rest) = f_ref − f_n, solved for the new rate
        # ḋ⁺ with d⁺ = d + dt ḋ⁺:  (M + dt D + dt² K) ḋ⁺ = M ḋ + dt (f_ref − f_n − K (d − rest) + D v_ff).
        v_ff = f_ref_rate / g.contact_stiffness if pressing and g.contact_stiffness > 0 else 0.0
        d_dot = (g.mass * self.d_dot + dt * (f_ref - f - K * (self.d - rest) + g.damping * v_ff)) / (
            g.mass + dt * g.damping + dt * dt * K
        )
        d_dot = float(np.clip(d_dot, -g.max_speed, g.max_speed))
        d = self.d + dt * d_dot
        if not g.min_offset <= d <= g.max_offset:  # at a limit: stop there (no wind-up of the rate)
            d, d_dot = float(np.clip(d, g.min_offset, g.max_offset)), 0.0
        self.d, self.d_dot = d, d_dot
        return self.d


def force_setpoint(t: float, contact_window: tuple[float, float], f_ref: float, ramp: float) -> float:
    """The normal-force setpoint at trajectory time ``t``: 0 outside the contact window, ``f_ref``
    inside, reached by a linear ramp of ``ramp`` seconds from the window's start so the pad lands
    softly."""
    t0, t1 = contact_window
    if not t0 <= t <= t1:
        return 0.0
    return f_ref if ramp <= 0.0 else f_ref * min(1.0, (t - t0) / ramp)
