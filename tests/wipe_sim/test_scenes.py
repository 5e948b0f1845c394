"""The scene families of wipe_sim.scenes: on the table, the shapes they promise, the counts."""

import numpy as np
import pytest

from wipe_sim.env import EnvConfig, WipeVectorEnv, dirty_pixels, observe
from wipe_sim.scenes import HELD_OUT_SCENES, SCENES, SPARSE_COUNT, TRAIN_SCENES, sample_mix, sample_scenes
from wipe_sim.sde import SDEParams

P = SDEParams()


@pytest.mark.parametrize("kind", SCENES)
def test_every_family_starts_on_the_table_and_is_reproducible(kind):
    a = sample_mix(kind, np.random.default_rng(3), 20)
    b = sample_mix(kind, np.random.default_rng(3), 20)
    np.testing.assert_array_equal(a, b)
    present = ~np.isnan(a).all(-1)
    assert np.isfinite(a[present]).all() and a[present].min() >= 0 and a[present].max() <= 1
    counts = present.sum(1)
    if kind == "sparse":
        assert counts.min() >= SPARSE_COUNT[0] and counts.max() <= SPARSE_COUNT[1]
    else:
        assert counts.min() >= 50 and counts.max() <= 2000 and counts.max() > 4 * counts.min()
    assert present[:, 0].all() and not np.any(present[:, 1:] & ~present[:, :-1])  # padding at the end


def test_held_out_families_are_not_trained_on():
    assert not set(TRAIN_SCENES) & set(HELD_OUT_SCENES) and set(TRAIN_SCENES) | set(HELD_OUT_SCENES) == set(SCENES)


def _second_moments(points):
    c = points - points.mean(0)
    return np.sort(np.linalg.eigvalsh(c.T @ c / len(c)))


def test_shapes_differ_as_named():
    rng = np.random.default_rng(0)
    streaks = sample_scenes("streak", rng, 200, 400)
    rings = sample_scenes("ring", rng, 200, 400)
    edges = sample_scenes("edge", rng, 200, 400)
    scatter = sample_scenes("scatter", rng, 200, 400)
    # a single streak is long and thin: its smallest principal spread is far below its largest
    single = [s for s in streaks if _second_moments(s)[0] < 1e-3]
    assert len(single) > 20

    # an arc or ring is hollow: few particles near its centre of mass, relative to its RMS radius
    def core(points):
        d = np.linalg.norm(points - points.mean(0), axis=1)
        return np.mean(d < 0.3 * np.sqrt(np.mean(d**2)))

    hollow = np.mean([core(r) for r in rings])
    assert hollow < 0.5 * np.mean([core(g) for g in sample_scenes("gaussian", rng, 200, 400)])
    # edge clusters hug an edge: most particles within 10 cm of one
    near_edge = np.mean(np.minimum(edges, 1 - edges).min(-1) < 0.1)
    assert near_edge > 0.7 and np.mean(np.minimum(scatter, 1 - scatter).min(-1) < 0.1) < 0.6
    # far-apart clusters cover less of the table than a scatter of as many particles
    clusters = sample_scenes("clusters", rng, 200, 400)
    none = np.zeros((200, 400), bool)
    assert np.median(dirty_pixels(observe(clusters, none, P))) < np.median(dirty_pixels(observe(scatter, none, P)))


def test_mixes_draw_from_their_families_and_the_env_reads_nan_rows_as_absent():
    envs = WipeVectorEnv("crumbs", num_envs=16, seed=0, config=EnvConfig(scene="train", count_range=(50, 2000)))
    obs, info = envs.reset()
    assert envs.config.n_particles == 2000 and obs.shape == (16, 1, 64, 64)
    absent = envs._core.absorbed.sum(1)
    assert absent.min() >= 0 and absent.max() > 0 and np.all(info["metric"] >= 0.02)
    with pytest.raises(ValueError, match="unknown scene"):
        sample_mix("blob", np.random.default_rng(0), 1)
    with pytest.raises(ValueError, match="sample_mix"):
        sample_scenes("train", np.random.default_rng(0), 1)
