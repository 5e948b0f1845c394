"""The admittance law against a 1-D spring contact: force regulation, approach, release, limits."""

import numpy as np
import pytest

from wipe_control.admittance import AdmittanceGains, NormalAdmittance, force_setpoint

DT = 1.0 / 250.0


def press(
    k_e: float,
    gap: float,
    seconds: float,
    gains: AdmittanceGains | None = None,
    ramp: float = 0.3,
    feedforward: bool = False,
):
    """Pad target = admittance offset d (the position-controlled arm follows it exactly); the table
    surface is ``gap`` metres below the planned pad and pushes back with k_e · penetration. The
    setpoint ramps to 10 N over ``ramp`` seconds, as in the controller (with ``feedforward`` its
    rate is given to the law, as the controller does). Unless ``gains`` say otherwise, the law
    alone: no low-pass on the force (for the damped sponge of the sim, see the last test)."""
    adm = NormalAdmittance(gains or AdmittanceGains(force_cutoff_hz=0.0))
    forces, offsets = [], []
    f = 0.0
    for k in range(int(seconds / DT)):
        rate = 10.0 / ramp if feedforward and ramp > 0 and k * DT < ramp else 0.0
        d = adm.step(f, force_setpoint(k * DT, (0.0, seconds), 10.0, ramp), DT, pressing=True, f_ref_rate=rate)
        f = k_e * max(0.0, d - gap)
        forces.append(f)
        offsets.append(d)
    return np.array(forces), np.array(offsets)


@pytest.mark.parametrize("k_e", [3e3, 3e4, 3e5])  # 3e3 N/m: the simulated pad (wipe_sim.world)
def test_regulates_force_on_springs_of_any_stiffness(k_e):
    forces, _ = press(k_e, gap=0.0, seconds=3.0)
    assert forces[-1] == pytest.approx(10.0, abs=0.05)  # K = 0: no steady-state error
    assert forces.max() < 11.0  # a soft landing, far from the 25 N limit
    settled = forces[int(2.0 / DT) :]
    assert np.sqrt(np.mean((settled - 10.0) ** 2)) < 0.1


def test_a_force_step_on_a_very_stiff_table_overshoots_but_settles():
    forces, _ = press(1e5, gap=0.0, seconds=2.0, ramp=0.0)
    assert 10.5 < forces.max() < 25.0
    assert forces[-1] == pytest.approx(10.0, abs=0.05)


def test_approaches_a_lower_table_at_f_ref_over_D_and_then_presses():
    gains = AdmittanceGains(force_cutoff_hz=0.0)
    forces, offsets = press(2e4, gap=0.005, seconds=3.0, gains=gains, ramp=0.0)
    first = int(np.argmax(forces > 0))
    speed = offsets[first - 1] / (first * DT)
    assert speed == pytest.approx(10.0 / gains.damping, rel=0.05)
    assert forces[-1] == pytest.approx(10.0, abs=0.05)
    assert offsets[-1] == pytest.approx(0.005 + 10.0 / 2e4, abs=1e-5)


def test_offset_saturates_when_there_is_no_table():
    gains = AdmittanceGains(max_offset=0.01, max_speed=0.02)
    _, offsets = press(0.0, gap=0.0, seconds=2.0, gains=gains)
    assert np.all(np.diff(offsets) <= 0.02 * DT + 1e-12)
    assert offsets[-1] == pytest.approx(0.01)


def test_release_pulls_the_offset_back_to_zero():
    adm = NormalAdmittance()
    for _ in range(500):
        adm.step(0.0, 10.0, DT, pressing=True)
    assert adm.d > 0.015
    for _ in range(int(3.0 / DT)):
        adm.step(0.0, 0.0, DT, pressing=False)
    assert abs(adm.d) < 1e-3


def test_stable_with_long_steps_thanks_to_implicit_euler():
    # 20 ms steps with D/M = 1000/s: explicit Euler would diverge (dt D / M = 20 > 2).
    adm = NormalAdmittance(AdmittanceGains(force_cutoff_hz=0.0))
    f = 0.0
    for _ in range(300):
        d = adm.step(f, 10.0, 0.02, pressing=True)
        f = 2e3 * max(0.0, d)
    assert f == pytest.approx(10.0, abs=0.05)


def test_low_pass_attenuates_noise():
    rng = np.random.default_rng(0)
    adm = NormalAdmittance(AdmittanceGains(force_cutoff_hz=10.0))
    noisy = 10.0 + rng.normal(0.0, 2.0, 2000)
    filtered = np.array([adm.filter_force(f, DT) for f in noisy])
    assert filtered[500:].std() < 0.5 * noisy.std()
    assert filtered[500:].mean() == pytest.approx(10.0, abs=0.2)


def test_bad_inputs_raise():
    adm = NormalAdmittance()
    with pytest.raises(ValueError):
        adm.step(float("nan"), 10.0, DT, True)
    with pytest.raises(ValueError):
        adm.step(1.0, 10.0, -DT, True)
    with pytest.raises(ValueError):
        AdmittanceGains(mass=0.0)
    with pytest.raises(ValueError):
        AdmittanceGains(min_offset=0.01)
    assert adm.step(5.0, 10.0, 0.0, True) == 0.0


def test_force_setpoint_ramps_inside_the_window_only():
    window = (1.0, 3.0)
    assert force_setpoint(0.99, window, 10.0, 0.5) == 0.0
    assert force_setpoint(1.25, window, 10.0, 0.5) == pytest.approx(5.0)
    assert force_setpoint(2.0, window, 10.0, 0.5) == 10.0
    assert force_setpoint(3.01, window, 10.0, 0.5) == 0.0
    assert force_setpoint(1.0, window, 10.0, 0.0) == 10.0


@pytest.mark.parametrize("k_e", [3e3, 1.5e3])  # the simulated pad flat on the table, and on one edge
def test_the_setpoint_rate_fed_forward_removes_the_ramp_lag(k_e):
    """Without feedforward the force lags a 0.3 s ramp by ~D ḟ_ref / k_e (3 N at its end on the flat
    pad); moving in at ḟ_ref / k_c follows it, and a contact softer than k_c never overshoots."""
    end = int(0.3 / DT)
    lagging, _ = press(k_e, gap=0.0, seconds=1.0)
    following, _ = press(k_e, gap=0.0, seconds=1.0, feedforward=True)
    assert 10.0 - lagging[end] > 2.5
    assert 10.0 - following[end] < 0.5 * (10.0 - lagging[end])
    assert following.max() < 10.1
    ramp = np.minimum(np.arange(len(following)) * DT / 0.3, 1.0) * 10.0
    assert np.sqrt(np.mean((following - ramp) ** 2)) < 0.5 * np.sqrt(np.mean((lagging - ramp) ** 2))


def sponge(cutoff_hz: float, delay: float = 0.03, hold: int = 2, k: float = 3000.0, c: float = 240.0) -> np.ndarray:
    """The sim's pad: a damped sponge (f = k x + c ẋ while touching, 4 points x 750 N/m and 60 N s/m)
    under a stiff position servo at 240 Hz; the law sees the force ``delay`` s late and commands
    every ``hold`` steps (the graph). Returns the contact force over 3 s of pressing at 10 N."""
    dt = 1.0 / 240.0
    adm = NormalAdmittance(AdmittanceGains(force_cutoff_hz=cutoff_hz))
    lag, x, target, forces = int(round(delay / dt)), 0.0, 0.0, []
    for i in range(int(3.0 / dt)):
        x_dot, x = (target - x) / dt, target
        forces.append(max(0.0, k * x + c * x_dot) if x > 0 else 0.0)
        if i % hold == 0:
            measured = forces[-1 - lag] if len(forces) > lag else 0.0
            target = adm.step(measured, force_setpoint(i * dt, (0.0, 3.0), 10.0, 0.3), hold * dt, pressing=True)
    return np.array(forces)


def test_the_force_low_pass_stops_the_limit_cycle_on_the_damped_sponge():
    """Above a few hertz the sponge's force answers the pad's velocity (c ẋ) more than its depth:
    with 30 ms of delay the unfiltered loop cycles between 0 and ~24 N; 5 Hz holds 10 N."""
    settled = slice(240, None)  # after the first second
    unfiltered, filtered = sponge(0.0)[settled], sponge(5.0)[settled]
    assert np.sqrt(np.mean((unfiltered - 10.0) ** 2)) > 3.0 and unfiltered.min() == 0.0
    assert np.sqrt(np.mean((filtered - 10.0) ** 2)) < 0.3 and filtered.max() < 11.0
