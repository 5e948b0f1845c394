"""The executive's wipe loop (paper Fig. 2), free of ROS: observe -> plan wipe -> optimize ->
execute until the table is clean. ``wipe_planner.executive`` hands it the stages as plain callables.

Rules of one goal:
- Observe before every decision: at the start and after every wipe tried (run, stopped or refused).
- Dirt out of reach (``Stages.reach``: no free base pose puts the pad on it) is left out of the
  mask the loop plans on and judges clean; once the rest is clean the goal ends unclean, naming
  how many dirty pixels are out of reach.
- Done when ``mission.CleanCriterion`` holds; for crumbs with ``push_to_bin`` the gathered pile is
  then pushed into the bin (paper §VI): from the first mask on which the crumbs are gathered, and
  while they stay one pile (``mission.pile_spread`` below ``pile_spread``), each wipe is the
  planner's next push toward the bin (task ``bin``), and the goal is done when the mask is clean;
  once the crumbs no longer form one pile the policy gathers them again, and where the planner has
  no push that brings them closer to the bin the policy's wipe is taken instead. Crumbs closer
  together than ``gather_spread`` go to the bin wherever they lie, and so do crumbs the policy has
  brought no closer to the centre in ``gather_stall`` observations (then for the rest of the
  goal, however they spread), and so do the crumbs left once the pushes have taken all but
  ``bin_progress`` of the dirty pixels off the table. Unclean after ``max_wipes``
  wipes that moved the robot; aborted after ``max_failed_wipes`` failed wipes in a row, on an
  error, or on cancel.
- A refused wipe is retried shortened (``shorten_on_failure``), at each fraction first its last
  part (same end and direction: the optimizer mostly misses a wipe's start, at the reach's edge),
  then its first part (same start and direction); a push to the bin first its first part (a
  push moves the crumbs at its start: its last part starts past them); a policy
  wipe refused at every length gives way, in the same round, to up to ``replans`` further
  proposals of the planner (every refused wipe avoided), then to the fallback heuristic's wipe;
  a push to the bin, to up to ``replans`` further pushes (and, where the planner has none left,
  to the policy's wipe).
- A wipe that changed nothing is not planned again on the same evidence (the wipe as proposed,
  which a shortened part stands for). A wipe that ran to its end is idle when at most
  ``unchanged_px`` pixels changed or the task's measure fell by less than ``idle_gain`` of itself
  (crumbs being gathered: eq. (2)'s error; in the bin phase and for spills: the dirty pixels, so
  a staging push is idle too, and the next push starts elsewhere):
  a perceived mask flickers by more than a few pixels. Until the measure falls by ``idle_gain``
  below the mask the first idle wipe was planned on (by pixels: until the mask differs from it
  in more), the planner avoids the idle wipes, and a proposal with both ends within
  ``same_wipe_tolerance`` of one is replaced by the fallback's wipe (the round a failed, skipped
  wipe when that repeats one too).
- Nor is a push to the bin that ran ``bin_repeats`` times in a row, whatever the mask shows: the
  planner is asked to avoid it, and proposed anyway it is skipped.
- Nor is a wipe the optimizer refused at every length, for the rest of the goal (a refusal
  depends on the wipe and the obstacles, not on the dirt): the planner is asked to avoid the
  refused and the idle wipes (``plan``'s third argument).
- Failure messages quote the optimizer and the controller verbatim, beside the length that was sent.
- No wipe starts on stale inputs: before each wipe is planned, the ages ``inputs()`` gives of the
  mask, /perception/obstacles and /joint_states (what the optimizer plans from) are checked
  against ``max_mask_age``, ``max_obstacle_age``, ``max_state_age``; one missing, older than its
  limit or stamped further ahead is waited for up to ``input_wait``, then the goal aborts, naming
  the input and its age.

Wipes are (x, y, theta, length): start in the table frame (m), direction (rad), length (m).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

from wipe_planner import mission
from wipe_planner.reach_map import out_of_reach


class Wipe(NamedTuple):
    x: float
    y: float
    theta: float
    length: float

    def shortened(self, fraction: float) -> Wipe:
        """The first ``fraction`` of the wipe: same start and direction."""
        return Wipe(self.x, self.y, self.theta, self.length * fraction)

    def tail(self, fraction: float) -> Wipe:
        """The last ``fraction`` of the wipe: same end and direction."""
        skip = self.length * (1.0 - fraction)
        return Wipe(
            self.x + skip * np.cos(self.theta), self.y + skip * np.sin(self.theta), self.theta, self.length * fraction
        )

    def ends(self) -> np.ndarray:
        """(2, 2) start and end point (m)."""
        start = np.array([self.x, self.y], float)
        return np.stack([start, start + self.length * np.array([np.cos(self.theta), np.sin(self.theta)])])


class NoWipe(Exception):
    """plan(): the planner has no wipe for this mask (task ``bin``: no reachable push); its message."""


class Refused(Exception):
    """optimize(): the trajectory optimizer refused the wipe; the message is the optimizer's own."""


class Stopped(Exception):
    """execute(): the controller stopped the robot during the wipe; the message is the controller's own."""


class Cancelled(Exception):
    """execute(): the goal was cancelled during the wipe (the robot is stopped)."""


@dataclass(frozen=True)
class Rules:
    """What one goal asks and how the loop treats failures (the executive's parameters)."""

    task: str = "crumbs"
    """crumbs | spills: the task of a goal that names none"""
    max_wipes: int = 20
    """wipes that moved the robot (finished or stopped) before the goal ends unclean (paper: N = 20)"""
    reach_limited: bool = True
    """leave the dirt out of reach (/planner/reach_mask) out of the planning and the clean test"""
    table_size: tuple[float, float] = (1.0, 1.0)
    """table width and depth (m): the mask's extent"""
    criterion: mission.CleanCriterion = mission.CleanCriterion()
    shorten_on_failure: tuple[float, ...] = (0.6, 0.35)
    """fractions of its length a refused wipe is retried at, in order: at each, its last part (the
    end kept), then its first part (the start kept)"""
    push_to_bin: bool = True
    """crumbs: once gathered, push the pile into the bin (the planner's task ``bin``)"""
    pile_spread: float = 0.15
    """once at the bin, the crumbs are pushed on while their spread about their own centroid is
    below this (m²; 0.17 is an even scatter over a 1 m table), else gathered again"""
    gather_spread: float = 0.025
    """crumbs closer together than this (m², about their own centroid) go to the bin wherever they
    lie (paper §VI: "once all crumbs are closely together"), not only once gathered at the centre"""
    gather_share: float = 0.75
    """crumbs of which this share lies within ``gather_radius`` of their median point go to the bin
    as they lie: the few apart from the pile (where the pad cannot get behind them) no longer hold
    back the pushes (0: never)"""
    gather_radius: float = 0.15
    """radius (m) of the pile ``gather_share`` counts (paper §VI: "within about 15 cm")"""
    gather_stall: int = 4
    """crumbs whose eq. (2) error has not fallen ``gather_gain`` below its best in this many
    observations go to the bin as they lie, and stay in the bin phase however they spread (0: never)"""
    gather_gain: float = 0.05
    """share of its best eq. (2) error that the last ``gather_stall`` observations must gain"""
    bin_progress: float = 0.7
    """once the bin pushes leave at most this fraction of the dirty pixels seen when they began,
    the rest go to the bin as they lie, however they spread (0: never)"""
    max_failed_wipes: int = 3
    """failed wipes in a row (refused at every length, stopped, skipped) before the goal aborts"""
    replans: int = 1
    """a policy wipe or a push refused at every length: further proposals of the planner in the same round"""
    fallback_heuristic: bool = True
    """a policy wipe refused at every length, or repeating an idle wipe, gives way to the fallback's"""
    unchanged_px: int = 2
    """a finished wipe changed nothing when at most this many mask pixels changed (perception noise)"""
    idle_gain: float = 0.05
    """... or when the task's measure fell by less than this fraction of itself; idle wipes are
    forgotten once the measure falls this far below their evidence's (0: pixels only, both)"""
    same_wipe_tolerance: float = 0.03
    """two wipes are the same when their starts and their ends lie this close (m)"""
    bin_repeats: int = 2
    """in the bin phase the same push runs at most this many times in a row (0: no limit): the
    perceived dirty pixels flicker by more than ``idle_gain``, so a push that moves no crumb can
    look as if it did"""
    max_mask_age: float = 2.0
    """a wipe starts only on a /perception/dirt_mask at most this old (s, ROS time; 0: unchecked)"""
    max_obstacle_age: float = 3.0
    """... and on /perception/obstacles at most this old (s; wipe_trajopt's max_obstacle_age; 0: unchecked)"""
    max_state_age: float = 0.5
    """... and on /joint_states at most this old (s; wipe_trajopt's max_state_age; 0: unchecked)"""
    input_wait: float = 5.0
    """a stale input is waited for this long (wall s) before the wipe is refused and the goal aborts"""

    def __post_init__(self):
        if self.task not in mission.TASKS:
            raise ValueError(f"unknown task {self.task!r}; expected one of {mission.TASKS}")
        if not 0 <= self.gather_gain < 1:
            raise ValueError(f"gather_gain must be in [0, 1), got {self.gather_gain}")


@dataclass
class Stages:
    """The callables the loop drives. ``optimize`` raises Refused, ``execute`` Stopped or Cancelled;
    any RuntimeError from a stage aborts the goal with its message."""

    observe: Callable[[], np.ndarray]
    """a fresh 64x64 uint8 mask (255 = dirty), taken after the last motion has settled"""
    plan: Callable[[np.ndarray, str, list[Wipe]], Wipe]
    """the planner's wipe for a mask and task (crumbs | spills | bin), avoiding the given wipes;
    raises NoWipe when it has none"""
    optimize: Callable[[Wipe], Any]
    """a plan (trajectory) for the wipe, or raises Refused"""
    execute: Callable[[Any], None]
    fallback: Callable[[np.ndarray, str], Wipe] | None = None
    """the heuristic's wipe for a mask (wipe_sim.baselines.GreedyBaseline in the executive)"""
    cancelled: Callable[[], bool] = lambda: False
    progress: Callable[[str, int, np.ndarray | None, Wipe | None], None] = lambda stage, index, mask, wipe: None
    """(stage, wipe index, mask, wipe): observe | plan | optimize | execute, as the action's feedback"""
    warn: Callable[[str], None] = lambda text: None
    info: Callable[[str], None] = lambda text: None
    inputs: Callable[[], dict[str, float | None]] = dict
    """the age (s; None: none received) of each input a wipe starts on, by topic (INPUT_LIMITS);
    a topic left out is not checked"""
    wait: Callable[[float], None] = time.sleep
    """wait this long (wall s) for a stale input"""
    reach: Callable[[], np.ndarray | None] = lambda: None
    """the 64x64 bool mask of the pixels the pad can wipe from some free base pose
    (:func:`wipe_planner.reach_map.reach_map`; None: not known, all count)"""


#: The inputs a wipe starts on and the Rules field of each one's age limit.
INPUT_LIMITS = {
    "/perception/dirt_mask": "max_mask_age",
    "/perception/obstacles": "max_obstacle_age",
    "/joint_states": "max_state_age",
}


def stale_inputs(ages: dict[str, float | None], rules: Rules) -> list[str]:
    """Why each input of ``ages`` (seconds, by topic) is too old to start a wipe on: none received,
    older than its limit, or stamped more than it ahead of the clock (a reset); [] when all are fresh."""
    stale = []
    for topic, limit_name in INPUT_LIMITS.items():
        limit = getattr(rules, limit_name)
        if limit <= 0 or topic not in ages:
            continue
        age = ages[topic]
        if age is None:
            stale.append(f"no {topic} received")
        elif age > limit:
            stale.append(f"{topic} is {age:.2f} s old (at most {limit:g} s, {limit_name})")
        elif age < -limit:
            stale.append(f"{topic} is stamped {-age:.2f} s ahead of the clock (at most {limit:g} s, {limit_name})")
    return stale


@dataclass
class Outcome:
    """How a goal ended: ``status`` succeeded | unclean | aborted | cancelled, and its tallies."""

    status: str = "aborted"
    message: str = ""
    wipes_used: int = 0
    mask: np.ndarray | None = None
    """the last mask observed (None before the first)"""
    finished: int = 0
    stopped: int = 0
    refused: int = 0
    skipped: int = 0
    failures: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.status == "succeeded"


class _Failed(Exception):
    def __init__(self, message: str, kind: str):
        super().__init__(message)
        self.kind = kind  # refused | stopped | skipped


def changed_px(before: np.ndarray, after: np.ndarray) -> int:
    """Pixels whose dirty/clean state differs between two masks."""
    return int(np.count_nonzero((before > 0) != (after > 0)))


def same_wipe(a: Wipe, b: Wipe, tolerance: float) -> bool:
    """Both ends of the two wipes within ``tolerance`` (m) of each other."""
    return bool(np.all(np.linalg.norm(a.ends() - b.ends(), axis=1) <= tolerance))


class WipeLoop:
    """Runs one goal: ``WipeLoop(rules, stages).run()`` -> Outcome."""

    def __init__(self, rules: Rules, stages: Stages):
        self.rules, self.stages = rules, stages
        self._last_finished: tuple[Wipe, np.ndarray, bool] | None = (
            None  # last wipe run to its end, its mask, to the bin
        )
        self._idle: list[Wipe] = []  # finished wipes that changed nothing on the evidence below
        self._evidence: tuple[np.ndarray, bool] | None = None
        self._refused: list[Wipe] = []  # planner wipes refused at every length in this goal
        self._errors: list[float] = []  # eq. (2) errors observed while gathering
        self._stalled = False  # the gathering stalled: in the bin phase for good
        self._bin_entry_px = 0  # dirty pixels when the bin phase began
        self._streak: tuple[Wipe | None, int] = (None, 0)  # the last wipe run to its end, times in a row

    def run(self) -> Outcome:
        r, s, out = self.rules, self.stages, Outcome()
        to_bin, failed_in_row, index = False, 0, 0
        try:
            while True:
                out.mask = seen = s.observe()
                s.progress("observe", index, seen, None)
                lost = out_of_reach(seen, s.reach() if r.reach_limited else None)  # the rest is planned on
                mask = np.where(lost, 0, seen).astype(seen.dtype)
                self._note_evidence(mask)
                to_bin, clean = self._phase(mask, to_bin)
                if clean and np.count_nonzero(lost) > r.criterion.tolerance_px:
                    out.status = "unclean"
                    out.message = (
                        f"{r.task}: clean within reach after {out.wipes_used} wipes; {np.count_nonzero(lost)} "
                        f"dirty px left out of reach (no free base pose beside the table reaches them)"
                    )
                    break
                if clean:
                    out.status, out.message = "succeeded", f"{r.task}: clean after {out.wipes_used} wipes"
                    break
                if out.wipes_used >= r.max_wipes:
                    out.status, out.message = "unclean", f"{r.task}: not clean after {r.max_wipes} wipes"
                    break
                if s.cancelled():
                    raise Cancelled()
                index = out.wipes_used + 1
                self._await_inputs(index)
                try:
                    s.progress("plan", index, mask, None)
                    if to_bin:  # crumbs gathered: push the pile into the bin (paper §VI)
                        try:
                            self._wipe(
                                index,
                                mask,
                                self._proposals(mask, "bin", "push to the bin", "next push to the bin"),
                                to_bin,
                            )
                        except NoWipe as why:  # no push gains: the policy gathers them on
                            s.info(f"no push toward the bin ({why}): gathering the crumbs on")
                            self._wipe(index, mask, self._candidates(mask), to_bin)
                    else:
                        self._wipe(index, mask, self._candidates(mask), to_bin)
                    out.finished += 1
                    out.wipes_used += 1
                    failed_in_row = 0
                except _Failed as err:
                    failed_in_row += 1
                    out.failures.append(str(err))
                    setattr(out, err.kind, getattr(out, err.kind) + 1)
                    out.wipes_used += err.kind == "stopped"  # a wipe the controller started counts
                    s.warn(f"wipe {index} failed ({failed_in_row} in a row, at most {r.max_failed_wipes}): {err}")
                    if failed_in_row >= r.max_failed_wipes:
                        raise RuntimeError(f"{failed_in_row} wipes failed in a row; the last: {err}") from None
        except Cancelled:
            out.status, out.message = "cancelled", "cancelled"
            return out
        except RuntimeError as err:
            out.status, out.message = "aborted", str(err)
            return out
        if out.failures:
            out.message += f" ({len(out.failures)} failed along the way, the last: {out.failures[-1]})"
        return out

    def _await_inputs(self, index: int, step: float = 0.1) -> None:
        """Return once every input is fresh; RuntimeError naming the stale ones after ``input_wait``."""
        r, s = self.rules, self.stages
        steps = max(0, round(r.input_wait / step))
        for k in range(steps + 1):
            stale = stale_inputs(s.inputs(), r)
            if not stale:
                return
            why = "; ".join(stale)
            if k == steps:
                raise RuntimeError(f"refusing to start wipe {index} on stale inputs (waited {k * step:.1f} s): {why}")
            if k == 0:
                s.warn(f"wipe {index} waits up to {r.input_wait:g} s for fresh inputs: {why}")
            if s.cancelled():
                raise Cancelled()
            s.wait(step)

    def _phase(self, mask: np.ndarray, to_bin: bool) -> tuple[bool, bool]:
        """(pushing the pile to the bin, done) on this mask: crumbs go to the bin once gathered or
        close together, and while they stay one pile; with the bin, done is a clean mask, else the
        criterion."""
        r = self.rules
        gathered = r.criterion.done(r.task, mask, r.table_size)
        if r.task != "crumbs" or not r.push_to_bin:
            return False, gathered
        spread = mission.pile_spread(mask, r.table_size)
        px = int(np.count_nonzero(mask))
        if to_bin and not self._stalled and px <= r.bin_progress * self._bin_entry_px:
            self.stages.info(
                f"the pushes took {1 - px / max(self._bin_entry_px, 1):.0%} of the dirt off the table: "
                f"the rest go to the bin as they lie"
            )
            self._stalled = True
        pile = spread < r.pile_spread or self._stalled
        close = spread < r.gather_spread or 0 < r.gather_share <= mission.gathered_share(
            mask, r.table_size, r.gather_radius
        )
        if not to_bin:
            self._bin_entry_px = px  # where the bin phase begins, if it does now
            self._errors.append(mission.crumbs_error(mask, r.table_size))
            k = r.gather_stall
            if k > 0 and len(self._errors) > k:
                self._stalled = min(self._errors[-k:]) > (1 - r.gather_gain) * min(self._errors[:-k])
            else:
                self._stalled = False
        if to_bin and not pile:
            self.stages.info("the crumbs no longer form one pile: gathering them again")
            self._errors = []
        elif (gathered or close or self._stalled) and not to_bin:
            why = (
                "gathered"
                if gathered
                else "close together"
                if close
                else f"no closer to the centre in {r.gather_stall} observations"
            )
            self.stages.info(f"crumbs {why}: pushing them into the bin")
        to_bin = (to_bin and pile) or gathered or close or self._stalled
        return to_bin, to_bin and px <= r.criterion.tolerance_px

    # ---- the rule for wipes that changed nothing --------------------------------------------------

    def _measure(self, mask: np.ndarray, to_bin: bool) -> float | None:
        """The task's measure of the dirt left (crumbs being gathered: eq. (2)'s error, m²; in the bin
        phase and for spills: dirty pixels); None where idleness is judged by pixels alone (``idle_gain`` 0)."""
        if self.rules.idle_gain <= 0:
            return None
        if self.rules.task == "crumbs" and not to_bin:
            return mission.crumbs_error(mask, self.rules.table_size)
        return float(np.count_nonzero(mask))

    def _note_evidence(self, mask: np.ndarray) -> None:
        """Record whether the last finished wipe changed the mask; forget the idle wipes once the
        mask differs from the evidence they were tried on."""
        r = self.rules
        if self._last_finished is not None:
            wipe, before, to_bin = self._last_finished
            self._last_finished = None
            m0, m1 = self._measure(before, to_bin), self._measure(mask, to_bin)
            if changed_px(before, mask) <= r.unchanged_px or (m0 is not None and m1 > (1.0 - r.idle_gain) * m0):
                if not self._idle:
                    self._evidence = (before, to_bin)
                self._idle.append(wipe)
        if self._idle:
            before, to_bin = self._evidence
            m0 = self._measure(before, to_bin)
            if (
                changed_px(before, mask) > r.unchanged_px
                if m0 is None
                else self._measure(mask, to_bin) < (1.0 - r.idle_gain) * m0
            ):
                self._idle.clear()

    def _repeats_idle(self, wipe: Wipe) -> bool:
        return any(same_wipe(wipe, idle, self.rules.same_wipe_tolerance) for idle in self._idle)

    def _worn_push(self, to_bin: bool) -> list[Wipe]:
        """[the push that ran ``bin_repeats`` times in a row] in the bin phase, else []."""
        wipe, runs = self._streak
        return [wipe] if to_bin and 0 < self.rules.bin_repeats <= runs else []

    def _proposals(
        self, mask: np.ndarray, task: str, name: str, next_name: str
    ) -> list[tuple[str, Callable[[], Wipe], bool]]:
        """The planner's wipe for ``task`` (asked for now) and its next ``replans`` (asked for when
        the one before was refused, avoiding it), as (name, thunk, the planner's)."""
        s = self.stages

        def avoid() -> list[Wipe]:
            return self._idle + self._refused + self._worn_push(task == "bin")

        wipe = Wipe(*s.plan(mask, task, avoid()))
        nxt = (next_name, lambda: Wipe(*s.plan(mask, task, avoid())), True)
        return [(name, lambda: wipe, True)] + [nxt] * self.rules.replans

    def _candidates(self, mask: np.ndarray) -> list[tuple[str, Callable[[], Wipe], bool]]:
        """The wipes to try in order: the policy's and its next (:meth:`_proposals`), then the fallback's."""
        r, s = self.rules, self.stages
        candidates = self._proposals(mask, r.task, "policy's wipe", "policy's next wipe")
        if s.fallback is not None and r.fallback_heuristic:
            candidates.append(("fallback's wipe", lambda: Wipe(*s.fallback(mask, r.task)), False))
        return candidates

    # ---- one wipe ---------------------------------------------------------------------------------

    def _wipe(self, index: int, mask: np.ndarray, candidates, to_bin: bool) -> None:
        """Optimize the first candidate that is no idle wipe and that the optimizer accepts at some
        length, and execute it; raises _Failed (robot stopped) when none can be done."""
        s, reasons, refused = self.stages, [], False
        for k, (name, make, planner) in enumerate(candidates):
            wipe = make()
            last = k == len(candidates) - 1
            what = f"the {name} ({wipe.x:.2f}, {wipe.y:.2f}) theta {wipe.theta:.2f} length {wipe.length:.2f}"
            if self._repeats_idle(wipe):
                reasons.append(f"{what} repeats a wipe that changed nothing on this mask")
            elif any(same_wipe(wipe, worn, self.rules.same_wipe_tolerance) for worn in self._worn_push(to_bin)):
                reasons.append(f"{what} ran {self._streak[1]} times in a row (bin_repeats)")
            elif any(same_wipe(wipe, no, self.rules.same_wipe_tolerance) for no in self._refused):
                reasons.append(f"{what} repeats a refused wipe")
            else:
                s.progress("optimize", index, mask, wipe)
                tried = []
                parts = ((wipe.tail, "end"), (wipe.shortened, "start"))  # a push moves what lies at its start
                attempts = [(1.0, wipe, "")] + [
                    (f, part(f), kept)
                    for f in self.rules.shorten_on_failure
                    for part, kept in parts[:: -1 if to_bin else 1]
                ]
                for fraction, attempt, kept in attempts:
                    try:
                        plan = s.optimize(attempt)
                    except Refused as why:
                        tried.append(f"length {attempt.length:.2f} m{f' ({kept} kept)' if kept else ''}: {why}")
                        continue
                    if fraction < 1.0:
                        s.warn(f"wipe shortened to {fraction:.0%} of its length, its {kept} kept: {'; '.join(tried)}")
                    self._execute(index, mask, attempt, plan, to_bin, wipe)
                    return
                refused = True
                if planner:
                    self._refused.append(wipe)
                reasons.append(f"the optimizer refused the {name} at every length ({'; '.join(tried)})")
            if not last:
                s.warn(f"{reasons[-1]}; trying the {candidates[k + 1][0]}")
        raise _Failed("; ".join(reasons), "refused" if refused else "skipped")

    def _execute(self, index: int, mask: np.ndarray, wipe: Wipe, plan, to_bin: bool, proposal: Wipe) -> None:
        """Run the plan of ``wipe`` (``proposal`` or a part of it); the idle and repeat rules
        remember the proposal, which the planner proposes again on the same evidence."""
        self.stages.progress("execute", index, mask, wipe)
        self.stages.info(f"wipe {index}: ({wipe.x:.2f}, {wipe.y:.2f}) theta {wipe.theta:.2f} length {wipe.length:.2f}")
        try:
            self.stages.execute(plan)
        except Stopped as why:
            raise _Failed(f"controller: {why}", "stopped") from None
        self._last_finished = (proposal, mask, to_bin)
        last, runs = self._streak
        same = last is not None and same_wipe(proposal, last, self.rules.same_wipe_tolerance)
        self._streak = (proposal, runs + 1 if same else 1)
