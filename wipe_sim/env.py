"""The wiping MDP of paper §IV-B..D and §VI as gymnasium environments.

State: the particles of :mod:`wipe_sim.sde` (positions (n, 2) in the ``table`` frame and the
absorbed flags s^z). Observation o(s) (§IV-B): the 64x64 ``mono8`` mask of DESIGN.md (pixel (r, c)
covers x ∈ [c w̄/64, (c+1) w̄/64), y ∈ [r h̄/64, (r+1) h̄/64)), 255 where at least one particle lies
on the table (s^z = 0 and inside T), else 0; given with a leading channel axis, shape (1, 64, 64).
Action a = (x, y, θ, ℓ) ∈ [0, w̄] x [0, h̄] x [0, 2π] x [0, L], L = min(w̄, h̄): start point,
direction and length of one wipe (out-of-range actions are clipped into that box; NaN is an error).

Metric, reward and termination, per task (all constants are fields of :class:`EnvConfig`):

- ``crumbs`` (gather the crumbs at the table centre c = (w̄/2, h̄/2)). The error of eq. (2) is read
  as the mean over the particles on the table surface (not absorbed, on or off the table) of the
  squared distance to the centre, e(s) = (1/n) Σ_i ‖(s_i^x, s_i^y) − c‖² [m²]. This is the reading
  under which the paper's two statements of the goal agree: e(s) < 0.02 m² means an RMS distance
  below √0.02 = 14.1 cm, "all particles within about 15 cm of the centre" (with the plain mean
  distance, 0.02 would mean 2 cm, which no 30-cm wiper reaches). ``info["metric"]`` = e(s); the
  episode terminates when e(s) < ``crumbs_done_error`` (0.02); the reward of a wipe is
  −``crumbs_reward_scale`` · e(s_{i+1}) (eq. 2 at the state after the wipe).
- ``spills`` (wipe all spill particles up). ``info["metric"]`` = the number of dirty pixels of
  o(s); the reward of a wipe is eq. (3) read as the decrease of dirty pixels,
  ``spills_reward_scale`` · (Σ_jk o_jk(s_i) − Σ_jk o_jk(s_{i+1})) / 255; the episode terminates
  when no dirty pixel is left.
- Both: if any particle on the table surface lies outside T after the wipe (``info["off_table"]``),
  the constant penalty μ (``mu``) is subtracted, at every wipe while that holds (§IV-D, §VI);
  episodes are truncated after N = ``max_wipes`` (20) wipes.

Initial states: :mod:`wipe_sim.scenes` (``gaussian`` = Fig. 6, the default; ``mixture`` = Fig. 8;
the other families and the ``train`` mix; NaN rows of given particles are absent particles);
a random crumbs scene that already meets the goal (3 % of the Gaussians) is redrawn.

Two environments share one batched core:

- :class:`WipeEnv`, a ``gymnasium.Env``, registered as ``WipeCrumbs-v0`` and ``WipeSpills-v0``
  (``gymnasium.make("wipe_sim.env:WipeCrumbs-v0")`` imports this module and makes one).
  ``reset(options={"particles": (n, 2) array})`` starts from given positions,
  ``reset(options={"scene": "mixture"})`` from a fresh mixture scene.
- :class:`WipeVectorEnv`, a ``gymnasium.vector.VectorEnv`` of B tables stepped together in numpy
  (the training environment)::

      envs = WipeVectorEnv("crumbs", num_envs=B, seed=0)
      obs, infos = envs.reset()                   # obs (B, 1, 64, 64) uint8
      obs, rew, term, trunc, infos = envs.step(actions)   # actions (B, 4); rew (B,) float32;
                                                  # term, trunc (B,) bool
  ``infos`` holds arrays of shape (B,): ``metric``, ``off_table``, ``wipes`` (wipes so far in the
  episode). Auto-reset is *same-step*: where ``term | trunc``, ``obs`` already is the first
  observation of the next episode and the last one of the finished episode is in
  ``infos["final_obs"]`` (B, 1, 64, 64) (rows where it is not done hold the current obs), with
  its ``metric``, ``off_table`` and ``wipes`` in ``infos["final_metric"]``, ``infos["final_off_table"]``
  and ``infos["final_wipes"]``. Store ``final_obs`` in the replay buffer as the next observation.

Deployment: :func:`inflate` dilates a perceived (sparse) mask by 2 px as §VI does before the
policy sees it; the training observation is o(s) itself (``EnvConfig.inflate_px`` = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import gymnasium as gym
import numpy as np

from wipe_sim.scenes import SceneParams, check_kind, sample_mix, sample_scenes
from wipe_sim.sde import SDEParams, off_table, on_table, simulate_wipe_batch

MASK_SIZE = 64
TASKS = ("crumbs", "spills")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the MDP besides the SDE parameters."""

    task: str = "crumbs"
    """``crumbs`` or ``spills``."""
    sde: SDEParams | None = None
    """Particle model; None = ``SDEParams.crumbs()`` / ``SDEParams.spills()`` for the task."""
    n_particles: int = 1000
    """Particles per table."""
    max_wipes: int = 20
    """N: wipes per episode before truncation."""
    mu: float = 1.0
    """μ: constant penalty per wipe after which any particle is off the table."""
    crumbs_done_error: float = 0.02
    """Crumbs episodes terminate once the eq. (2) error e(s) [m²] is below this."""
    crumbs_reward_scale: float = 10.0
    """Crumbs reward = −scale · e(s_{i+1})."""
    spills_reward_scale: float = 0.01
    """Spills reward = scale · (dirty pixels cleaned by the wipe)."""
    scene: str = "gaussian"
    """Initial-state family or mix of :mod:`wipe_sim.scenes` (``gaussian``, ..., ``train``, ``all``)."""
    count_range: tuple[int, int] | None = None
    """Particles per random scene drawn in this range (n_particles is then its top); None: n_particles."""
    scene_params: SceneParams = field(default_factory=SceneParams)
    """Ranges of the random scenes."""
    inflate_px: int = 0
    """Inflate each observation by this many pixels (0 in training; 2 mimics the deployed path)."""
    workers: int = 1
    """Threads that simulate the wipes of a vector env (see ``simulate_wipe_batch``)."""

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}: expected one of {TASKS}")
        check_kind(self.scene)
        if self.count_range is not None:
            object.__setattr__(self, "n_particles", int(self.count_range[1]))
        if self.sde is None:
            object.__setattr__(self, "sde", SDEParams.for_task(self.task))


def observe(positions: np.ndarray, absorbed: np.ndarray, params: SDEParams) -> np.ndarray:
    """o(s) (§IV-B): (..., n, 2) positions and (..., n) flags to (..., 64, 64) uint8 masks."""
    lead = absorbed.shape[:-1]
    flat_pos = positions.reshape(-1, *positions.shape[-2:])
    flat_abs = absorbed.reshape(-1, absorbed.shape[-1])
    masks = np.zeros((len(flat_pos), MASK_SIZE * MASK_SIZE), dtype=np.uint8)
    keep = ~flat_abs & on_table(flat_pos, params)
    b, i = np.nonzero(keep)
    c = np.minimum((flat_pos[b, i, 0] * (MASK_SIZE / params.table_w)).astype(np.int64), MASK_SIZE - 1)
    r = np.minimum((flat_pos[b, i, 1] * (MASK_SIZE / params.table_h)).astype(np.int64), MASK_SIZE - 1)
    masks[b, r * MASK_SIZE + c] = 255
    return masks.reshape(*lead, MASK_SIZE, MASK_SIZE)


def inflate(mask: np.ndarray, px: int = 2) -> np.ndarray:
    """Dilate a dirt mask (..., H, W) uint8 by ``px`` pixels with a disc (§VI: 2 px)."""
    if px <= 0:
        return mask.copy()
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    flat = mask.reshape(-1, *mask.shape[-2:])
    return np.stack([cv2.dilate(m, disc) for m in flat]).reshape(mask.shape)


def crumbs_error(positions: np.ndarray, absorbed: np.ndarray, params: SDEParams) -> np.ndarray:
    """e(s): mean squared distance [m²] of the particles on the table surface to the centre (eq. 2)."""
    centre = np.array([params.table_w / 2, params.table_h / 2])
    d2 = np.sum((positions - centre) ** 2, axis=-1)
    keep = ~absorbed
    return np.sum(d2 * keep, axis=-1) / np.maximum(np.sum(keep, axis=-1), 1)


def dirty_pixels(masks: np.ndarray) -> np.ndarray:
    """Number of dirty (non-zero) pixels of each (..., 64, 64) mask."""
    return np.count_nonzero(masks.reshape(*masks.shape[:-2], -1), axis=-1)


def action_bounds(params: SDEParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the action box A = [0, w̄] x [0, h̄] x [0, 2π] x [0, L] (§IV-B)."""
    return (
        np.zeros(4, dtype=np.float32),
        np.array([params.table_w, params.table_h, 2 * np.pi, params.L], dtype=np.float32),
    )


def initial_states(config: EnvConfig, rng: np.random.Generator, num: int) -> np.ndarray:
    """``num`` random initial states (num, n, 2) of ``config.scene`` (NaN rows: absent particles);
    crumbs scenes that already meet the goal are redrawn."""
    if config.count_range is not None:
        particles = sample_mix(config.scene, rng, num, config.count_range, config.sde, config.scene_params)
    else:
        particles = sample_scenes(config.scene, rng, num, config.n_particles, config.sde, config.scene_params)
    if config.task == "crumbs":
        absent = np.isnan(particles).all(-1)
        solved = np.nonzero(crumbs_error(np.nan_to_num(particles), absent, config.sde) < config.crumbs_done_error)[0]
        if len(solved):
            particles[solved] = initial_states(config, rng, len(solved))
    return particles


class _WipeCore:
    """B tables in numpy: the state, one batched wipe, metric, reward and termination."""

    def __init__(self, config: EnvConfig, num: int):
        self.cfg, self.num = config, num
        self.low, self.high = action_bounds(config.sde)
        self.positions = np.zeros((num, config.n_particles, 2))
        self.absorbed = np.zeros((num, config.n_particles), dtype=bool)
        self.wipes = np.zeros(num, dtype=np.int64)
        self.obs = np.zeros((num, MASK_SIZE, MASK_SIZE), dtype=np.uint8)

    def reset(self, idx: np.ndarray, rng: np.random.Generator, particles=None, scene: str | None = None):
        if particles is None:
            particles = self._sample(len(idx), rng, scene or self.cfg.scene)
        particles = np.asarray(particles, dtype=float)
        present = ~np.isnan(particles).all(-1)
        if particles.shape != (len(idx), self.cfg.n_particles, 2) or not np.all(np.isfinite(particles[present])):
            raise ValueError(
                f"particles must be a ({self.cfg.n_particles}, 2) array per table, finite rows or NaN "
                f"rows (absent particles), got shape {particles.shape[1:]}"
            )
        self.positions[idx] = np.where(present[..., None], particles, 0.0)
        self.absorbed[idx] = ~present
        self.wipes[idx] = 0
        self.obs[idx] = observe(self.positions[idx], self.absorbed[idx], self.cfg.sde)

    def _sample(self, num: int, rng: np.random.Generator, scene: str) -> np.ndarray:
        return initial_states(replace(self.cfg, scene=scene), rng, num)

    def metric(self) -> np.ndarray:
        if self.cfg.task == "crumbs":
            return crumbs_error(self.positions, self.absorbed, self.cfg.sde)
        return dirty_pixels(self.obs).astype(float)

    def info(self) -> dict:
        return {
            "metric": self.metric(),
            "off_table": off_table(self.positions, self.absorbed, self.cfg.sde),
            "wipes": self.wipes.copy(),
        }

    def step(self, actions: np.ndarray, rng: np.random.Generator):
        actions = np.asarray(actions, dtype=float)
        if actions.size != self.num * 4:
            raise ValueError(
                f"expected {self.num} wipe(s) (x, y, theta, length), got an array of shape {actions.shape}"
            )
        actions = actions.reshape(self.num, 4)
        if not np.all(np.isfinite(actions)):
            raise ValueError(f"wipe action contains NaN or inf: {actions}")
        actions = np.clip(actions, self.low, self.high)
        before = self.metric()
        self.positions, self.absorbed = simulate_wipe_batch(
            self.positions, self.absorbed, actions, self.cfg.sde, rng, workers=self.cfg.workers
        )
        self.obs = observe(self.positions, self.absorbed, self.cfg.sde)
        self.wipes += 1
        metric = self.metric()
        off = off_table(self.positions, self.absorbed, self.cfg.sde)
        if self.cfg.task == "crumbs":
            reward = -self.cfg.crumbs_reward_scale * metric  # eq. (2)
            terminated = metric < self.cfg.crumbs_done_error
        else:
            reward = self.cfg.spills_reward_scale * (before - metric)  # eq. (3)
            terminated = metric == 0
        reward = reward - self.cfg.mu * off  # §IV-D penalty
        truncated = ~terminated & (self.wipes >= self.cfg.max_wipes)
        return reward.astype(np.float32), terminated, truncated, metric, off

    def observation(self, idx=slice(None)) -> np.ndarray:
        obs = inflate(self.obs[idx], self.cfg.inflate_px) if self.cfg.inflate_px else self.obs[idx].copy()
        return obs[..., None, :, :]


def _config(task: str, config: EnvConfig | None) -> EnvConfig:
    return replace(config, task=task) if config is not None else EnvConfig(task=task)


class WipeEnv(gym.Env):
    """One table; see the module docstring for the MDP. ``info``: ``metric``, ``off_table``, ``wipes``."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "crumbs", seed: int | None = None, config: EnvConfig | None = None):
        self.config = _config(task, config)
        self._core = _WipeCore(self.config, 1)
        low, high = action_bounds(self.config.sde)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gym.spaces.Box(0, 255, (1, MASK_SIZE, MASK_SIZE), dtype=np.uint8)
        if seed is not None:
            super().reset(seed=seed)
            self.action_space.seed(seed)

    @property
    def positions(self) -> np.ndarray:
        """Particle positions (n, 2) in the table frame (evaluation only; not observed)."""
        return self._core.positions[0]

    @property
    def absorbed(self) -> np.ndarray:
        """Absorbed flags s^z (n,) (evaluation only; not observed)."""
        return self._core.absorbed[0]

    def _info(self) -> dict:
        return {key: value[0].item() for key, value in self._core.info().items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        particles = options.get("particles")
        self._core.reset(
            np.array([0]),
            self.np_random,
            None if particles is None else np.asarray(particles)[None],
            options.get("scene"),
        )
        return self._core.observation()[0], self._info()

    def step(self, action):
        reward, terminated, truncated, _, _ = self._core.step(action, self.np_random)
        return self._core.observation()[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()


class WipeVectorEnv(gym.vector.VectorEnv):
    """B tables stepped together with same-step auto-reset; see the module docstring for the API."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(
        self, task: str = "crumbs", num_envs: int = 64, seed: int | None = None, config: EnvConfig | None = None
    ):
        self.config = _config(task, config)
        self.num_envs = num_envs
        self._core = _WipeCore(self.config, num_envs)
        self._rng = np.random.default_rng(seed)
        low, high = action_bounds(self.config.sde)
        self.single_action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_observation_space = gym.spaces.Box(0, 255, (1, MASK_SIZE, MASK_SIZE), dtype=np.uint8)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        if seed is not None:
            self.action_space.seed(seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._core.reset(np.arange(self.num_envs), self._rng, (options or {}).get("particles"))
        return self._core.observation(), self._core.info()

    def step(self, actions):
        reward, terminated, truncated, metric, off = self._core.step(actions, self._rng)
        infos = {"metric": metric, "off_table": off, "wipes": self._core.wipes.copy()}
        done = terminated | truncated
        if done.any():
            final_obs = self._core.observation()
            final = {f"final_{key}": value for key, value in infos.items()}
            self._core.reset(np.nonzero(done)[0], self._rng)
            infos = {**self._core.info(), **final, "final_obs": final_obs}
        return self._core.observation(), reward, terminated, truncated, infos


for _task in TASKS:
    gym.register(id=f"Wipe{_task.capitalize()}-v0", entry_point="wipe_sim.env:WipeEnv", kwargs={"task": _task})
