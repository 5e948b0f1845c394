"""The particle model of eq. (1): invariants, the deterministic limit, and statistical equivalence
of the fast batched sampler (simulate_wipe_batch) with the plain step-by-step reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chisquare, ks_2samp

from wipe_sim.sde import (
    SDEParams,
    n_steps,
    off_table,
    on_table,
    simulate_wipe_batch,
    simulate_wipe_reference,
    wipe_duration,
    wiper_rect,
)

P_LEVEL = 1e-3  # two-sample tests: reject "same distribution" below this p-value


def _blob(n=200, seed=0, centre=(0.5, 0.5), std=0.08):
    return np.random.default_rng(seed).normal(centre, std, (n, 2))


def _swept(pos, action, p: SDEParams):
    """Particles inside the strip that the wiper sweeps (the only ones allowed to move)."""
    x, y, th, ell = action
    d = np.array([np.cos(th), np.sin(th)])
    rel = pos - (x, y)
    u, w = rel @ d, rel @ np.array([-d[1], d[0]])
    return (np.abs(w) <= p.wiper_across / 2) & (u >= -p.wiper_along / 2) & (u <= ell + p.wiper_along / 2)


def test_params_and_discretisation():
    assert SDEParams.crumbs().alpha == 0.01 and SDEParams.crumbs().lam == 0.0
    assert SDEParams.spills().lam == 2.0 and SDEParams.spills(alpha=0.05).alpha == 0.05
    p = SDEParams()
    assert (p.table_w, p.table_h, p.wiper_along, p.wiper_across, p.v, p.dt) == (1.0, 1.0, 0.05, 0.30, 0.15, 0.1)
    assert p.L == 1.0 and SDEParams(table_h=0.8).L == 0.8
    with pytest.raises(ValueError, match="unknown task"):
        SDEParams.for_task("mud")
    assert wipe_duration(0.3, p) == pytest.approx(2.0)
    assert list(n_steps(np.array([0.0, 0.015, 0.016, 0.3]), p)) == [0, 1, 2, 20]
    corners = wiper_rect(0.5, 0.5, np.pi / 2, p)
    assert np.ptp(corners[:, 0]) == pytest.approx(0.30) and np.ptp(corners[:, 1]) == pytest.approx(0.05)


@pytest.mark.parametrize("sim", ["reference", "batch"])
def test_mass_conserved_and_only_swept_particles_move(sim):
    p = SDEParams.spills(alpha=0.05)
    pos = np.random.default_rng(3).uniform(0, 1, (2000, 2))
    action = (0.2, 0.3, 0.7, 0.5)
    rng = np.random.default_rng(4)
    if sim == "reference":
        new, ab = simulate_wipe_reference(pos, np.zeros(len(pos), bool), action, p, rng)
    else:
        pos_in, ab_in = pos[None].copy(), np.zeros((1, len(pos)), bool)
        new, ab = simulate_wipe_batch(pos_in, ab_in, np.array([action]), p, rng)
        assert np.array_equal(pos_in[0], pos) and not ab_in.any()  # inputs not modified
        new, ab = new[0], ab[0]
    assert new.shape == pos.shape and np.all(np.isfinite(new))  # no particle created or lost
    moved = np.any(new != pos, axis=1)
    swept = _swept(pos, action, p)
    assert not np.any(moved & ~swept) and not np.any(ab & ~swept)
    assert moved[swept].mean() > 0.9 and 0.2 < ab[swept].mean() < 1.0


def test_absorbed_particles_and_zero_length_wipes_stay_put():
    p = SDEParams.spills()
    pos = _blob()[None]
    ab = np.zeros((1, len(pos[0])), bool)
    ab[0, ::2] = True
    new, ab2 = simulate_wipe_batch(pos, ab, np.array([[0.3, 0.5, 0.0, 0.5]]), p, np.random.default_rng(0))
    assert np.array_equal(new[0, ::2], pos[0, ::2]) and ab2[0, ::2].all()
    same, ab3 = simulate_wipe_batch(pos, ab, np.array([[0.3, 0.5, 0.0, 0.0]]), p, np.random.default_rng(0))
    assert np.array_equal(same, pos) and np.array_equal(ab3, ab)


def test_noise_free_pushing_matches_reference_exactly():
    """With α = 0 and λ = 0 the scheme is deterministic: both samplers must agree to rounding."""
    p = SDEParams(alpha=0.0, lam=0.0)
    pos = np.random.default_rng(1).uniform(0, 1, (3000, 2))
    actions = np.array([[0.2, 0.5, 0.0, 0.6], [0.7, 0.2, 2.0, 0.9], [0.5, 0.5, 4.0, 0.33], [0.95, 0.5, 0.1, 0.2]])
    batch, _ = simulate_wipe_batch(
        np.repeat(pos[None], len(actions), 0),
        np.zeros((len(actions), len(pos)), bool),
        actions,
        p,
        np.random.default_rng(0),
    )
    for b, a in enumerate(actions):
        ref, _ = simulate_wipe_reference(pos, np.zeros(len(pos), bool), a, p, np.random.default_rng(0))
        np.testing.assert_allclose(batch[b], ref, atol=1e-9)
    # Pushed crumbs pile up at the front of the wiper's final position, 5 cm deep.
    d = np.array([1.0, 0.0])
    pushed = _swept(pos, actions[0], p) & (pos[:, 0] < 0.8)
    u_end = (batch[0][pushed] - actions[0, :2]) @ d
    assert u_end.min() >= 0.6 - 0.025 - 1e-9 and u_end.max() <= 0.6 + 0.025 + 1e-9
    # The last action pushes particles over the edge x = 1: they stop just beyond it.
    assert off_table(batch[3:], np.zeros((1, len(pos)), bool), p)[0]
    assert np.all(batch[3][~on_table(batch[3], p), 0] <= 1.0 + 0.015 + 1e-9)


def test_closed_sets_on_the_edges():
    """Particles exactly on the wiper's front, back and side edges and on the table's edge are
    inside (closed sets): with α = 0 both samplers push them the whole wipe. Binary fractions keep
    every coordinate exact, so an open inequality anywhere would leave one of them behind."""
    p = SDEParams(wiper_along=0.25, wiper_across=0.5, v=0.25, dt=0.5, alpha=0.0)  # δ = 0.125, K = 4
    action = np.array([0.25, 0.25, 0.0, 0.5])  # w_0 = (0.25, 0.25)
    pos = np.array(
        [
            [0.375, 0.25],  # front edge at t_0
            [0.125, 0.25],  # back edge (it stays on it while pushed)
            [0.25, 0.5],  # side edge
            [0.25, 0.0],  # other side edge, on the table edge y = 0
            [0.25, 0.5 + 1e-7],
        ]
    )  # just beside the wiper: stays put
    expected = pos + np.array([[0.5, 0.0]] * 4 + [[0.0, 0.0]])
    ref, _ = simulate_wipe_reference(pos, np.zeros(5, bool), action, p, np.random.default_rng(0))
    batch, _ = simulate_wipe_batch(pos[None], np.zeros((1, 5), bool), action[None], p, np.random.default_rng(0))
    np.testing.assert_array_equal(ref, expected)
    np.testing.assert_array_equal(batch[0], expected)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="expected positions"):
        simulate_wipe_batch(
            np.zeros((2, 10, 2)), np.zeros((2, 10), bool), np.zeros((3, 4)), SDEParams(), np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="NaN"):
        simulate_wipe_batch(
            np.zeros((1, 10, 2)),
            np.zeros((1, 10), bool),
            np.array([[0.5, np.nan, 0.0, 0.3]]),
            SDEParams(),
            np.random.default_rng(0),
        )


def _outcomes(pos0, pos, ab, action, p):
    """Per-run summaries, and the pooled displacements (along, across the wipe) of the moved particles
    that stayed on the table surface (particles are independent, so pooling keeps samples i.i.d.)."""
    th = action[2]
    d = np.array([np.cos(th), np.sin(th)])
    moved = np.any(pos != pos0, axis=-1)
    rel = pos - pos0
    keep = moved & ~ab
    runs = {
        "moved mass": moved.mean(-1),
        "absorbed fraction": ab.mean(-1),
        "off-table fraction": (~ab & ~on_table(pos, p)).mean(-1),
    }
    pooled = {"along displacement": (rel @ d)[keep], "across displacement": (rel @ np.array([-d[1], d[0]]))[keep]}
    return runs, pooled


def _compare(pos0, action, p, runs=200, seed=0):
    """Two-sample tests between the reference and the batched sampler; returns {name: p-value}."""
    n = len(pos0)
    rng = np.random.default_rng(seed)
    ref = [simulate_wipe_reference(pos0, np.zeros(n, bool), action, p, rng) for _ in range(runs)]
    ref_pos, ref_ab = np.stack([r[0] for r in ref]), np.stack([r[1] for r in ref])
    fast_pos, fast_ab = simulate_wipe_batch(
        np.repeat(pos0[None], runs, 0),
        np.zeros((runs, n), bool),
        np.repeat(np.array([action]), runs, 0),
        p,
        np.random.default_rng(seed + 1),
    )
    a, b = _outcomes(pos0, ref_pos, ref_ab, action, p), _outcomes(pos0, fast_pos, fast_ab, action, p)
    pvalues = {}
    for (ra, pa), (rb, pb) in [(a, b)]:
        for key in ra:
            if np.ptp(ra[key]) == 0 and np.ptp(rb[key]) == 0:  # constant in both: must be equal
                pvalues[key] = 1.0 if ra[key][0] == rb[key][0] else 0.0
            else:
                pvalues[key] = ks_2samp(ra[key], rb[key]).pvalue
        for key in pa:
            pvalues[key] = ks_2samp(pa[key], pb[key]).pvalue
    return pvalues


SCENARIOS = {
    # name: (initial particles, action, params); each stresses one part of the fast sampler.
    "crumbs, long wipe (rebounds)": (_blob(), (0.2, 0.5, 0.0, 0.6), SDEParams.crumbs()),
    "spills (absorption)": (_blob(), (0.25, 0.45, 0.4, 0.5), SDEParams.spills()),
    "fig. 3 spill (α 0.05, λ 5)": (_blob(), (0.3, 0.45, 0.0, 0.4), SDEParams(alpha=0.05, lam=5.0)),
    "pushed over the edge": (
        np.column_stack([np.linspace(0.8, 1.0, 200), np.linspace(0.3, 0.7, 200)]),
        (0.75, 0.45, 0.3, 0.4),
        SDEParams.crumbs(alpha=0.03),
    ),
    "side exits": (
        np.column_stack([np.linspace(0.3, 0.7, 200), np.linspace(0.33, 0.37, 200)]),
        (0.3, 0.5, 0.0, 0.5),
        SDEParams.crumbs(alpha=0.03),
    ),
    "wiper skips (δ > a)": (_blob(), (0.3, 0.5, 0.2, 0.6), SDEParams.crumbs(v=0.6)),
    # W_t pokes out of T for the first steps, then lies inside it (the table test is skipped there).
    "from a corner (W_t partly off T)": (
        _blob(centre=(0.15, 0.15), std=0.06),
        (0.05, 0.1, 0.8, 0.6),
        SDEParams.crumbs(alpha=0.03),
    ),
    # W_t pokes out of T at every step; pushed particles diffuse off the edge y = 0 and stop there.
    "along the edge, absorbing": (
        np.column_stack([np.linspace(0.3, 0.7, 200), np.linspace(0.0, 0.02, 200)]),
        (0.25, 0.1, 0.0, 0.5),
        SDEParams.spills(alpha=0.03, lam=1.0),
    ),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_batch_is_statistically_indistinguishable_from_reference(name):
    pos0, action, p = SCENARIOS[name]
    pvalues = _compare(pos0, action, p)
    assert min(pvalues.values()) > P_LEVEL, pvalues


@pytest.mark.parametrize("sim", ["reference", "batch"])
def test_absorption_step_is_geometric(sim):
    """The Poisson process of rate λ absorbs a particle at its G-th step inside the wiper, with
    P(G = g) = q (1 - q)^(g - 1), q = 1 - exp(-λ h): the reference flips that coin every step, the
    batched sampler runs one exponential clock per particle. With α = 0 every particle starts inside
    W_0 and is pushed the whole wipe, so its displacement counts its inside steps."""
    p = SDEParams(alpha=0.0, lam=2.0)
    action = np.array([0.2, 0.5, 0.0, 0.6])  # K = 40 steps of h = 0.1
    n = 2000 if sim == "reference" else 20000
    pos0 = np.column_stack([np.linspace(0.18, 0.22, n), np.full(n, 0.5)])
    rng = np.random.default_rng(7)
    if sim == "reference":
        pos, ab = simulate_wipe_reference(pos0, np.zeros(n, bool), action, p, rng)
    else:
        pos, ab = simulate_wipe_batch(
            pos0.reshape(20, -1, 2), np.zeros((20, n // 20), bool), np.repeat(action[None], 20, 0), p, rng
        )
        pos, ab = pos.reshape(n, 2), ab.reshape(n)
    steps = np.rint((pos[:, 0] - pos0[:, 0]) / (p.v * p.dt)).astype(int)
    assert np.all(steps[~ab] == 40) and np.all((steps[ab] >= 1) & (steps[ab] <= 40))
    q = 1.0 - np.exp(-p.lam * p.dt)
    g = np.where(ab, steps, 41)  # 41: never absorbed
    bins = np.minimum(g, 12)  # 1..11, and 12 or later
    observed = np.bincount(bins, minlength=13)[1:]
    expected = n * np.append(q * (1 - q) ** np.arange(11), (1 - q) ** 11)
    assert chisquare(observed, expected).pvalue > P_LEVEL


def test_equivalence_test_has_power():
    """The same tests reject a sampler that is subtly wrong: the reference at twice the diffusion."""
    pos0, action, _ = SCENARIOS["crumbs, long wipe (rebounds)"]
    n, runs = len(pos0), 200
    rng = np.random.default_rng(0)
    ref = [simulate_wipe_reference(pos0, np.zeros(n, bool), action, SDEParams.crumbs(), rng) for _ in range(runs)]
    wrong = simulate_wipe_batch(
        np.repeat(pos0[None], runs, 0),
        np.zeros((runs, n), bool),
        np.repeat(np.array([action]), runs, 0),
        SDEParams.crumbs(alpha=0.015),
        np.random.default_rng(1),
    )
    _, a = _outcomes(pos0, np.stack([r[0] for r in ref]), np.stack([r[1] for r in ref]), action, SDEParams.crumbs())
    _, b = _outcomes(pos0, *wrong, action, SDEParams.crumbs())
    assert ks_2samp(a["across displacement"], b["across displacement"]).pvalue < P_LEVEL


def test_chunks_and_worker_threads_change_nothing_but_the_streams():
    """Splitting the batch into chunks keeps the invariants and samples the same distribution; the
    result is reproducible from the seed and does not depend on the number of threads."""
    p = SDEParams.spills()
    pos = np.repeat(_blob()[None], 300, 0)
    actions = np.repeat(np.array([[0.25, 0.45, 0.4, 0.5]]), 300, 0)
    ab = np.zeros(pos.shape[:2], bool)
    one = simulate_wipe_batch(pos, ab, actions, p, np.random.default_rng(5), chunk=300)
    two = [
        simulate_wipe_batch(pos, ab, actions, p, np.random.default_rng(5), workers=w, chunk=64) for w in (2, 2, 1, 3)
    ]
    for other in two[1:]:
        assert np.array_equal(two[0][0], other[0]) and np.array_equal(two[0][1], other[1])
    other_seed = simulate_wipe_batch(pos, ab, actions, p, np.random.default_rng(6), workers=2, chunk=64)
    assert not np.array_equal(two[0][0], other_seed[0])
    swept = _swept(pos[0], actions[0], p)
    for new, absorbed in (one, two[0]):
        assert not np.any(new[:, ~swept] != pos[:, ~swept]) and not absorbed[:, ~swept].any()
    a = _outcomes(pos[0], *one, actions[0], p)
    b = _outcomes(pos[0], *two[0], actions[0], p)
    for key in ("absorbed fraction",):
        assert ks_2samp(a[0][key], b[0][key]).pvalue > P_LEVEL
    for key in a[1]:
        assert ks_2samp(a[1][key], b[1][key]).pvalue > P_LEVEL
