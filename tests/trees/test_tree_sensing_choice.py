"""The sensing mode is a choice the tree builders make: which behaviours (and sub-trees) a tree is built from, for
the backend's declared ``contact_sensing``; no behaviour reads the flag; the steps of a phase hand over as the stage
machines they replaced did."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

import autoinsert.skills as skills
from autoinsert.review.describe import skill_parameters
from autoinsert.skills import (SENSING_VARIANTS, ArmSkill, ForceOnly, MotionAndForce, PhaseStep, SquareToRail,
                               for_sensing)
from autoinsert.skills.context import KEYS, NAMESPACE, backend_params
from autoinsert.trees import TREES, build_tree
from autoinsert.trees.phases import steps

MOTION = backend_params("kinematic")
FORCE = backend_params("pybullet")


def _classes(root: py_trees.behaviour.Behaviour) -> list[str]:
    """The behaviour classes of the tree, in pre-order (BackOff and the composites left out)."""
    from autoinsert.review.describe import preorder

    return [type(n).__name__ for n in preorder(root) if isinstance(n, ArmSkill) and n.name != "BackOff"]


def _phase(root: py_trees.behaviour.Behaviour, name: str) -> list[str]:
    node = next(n for n in root.iterate() if n.name == name)
    return [type(c).__name__ for c in node.children]


def test_exploratory_is_built_from_the_behaviours_of_its_sensing_mode() -> None:
    assert _classes(build_tree("exploratory", MOTION)) == [
        "PitchCornerContact", "SlideToRail", "SquareToRail", "SlideToRail",
        "LiftOffRails", "LevelOverSeat", "LowerIntoOpening", "SettleAgainstRail", "SettleAgainstRail",
        "CheckHeight", "ProbeRail", "ProbeRail"]
    assert _classes(build_tree("exploratory", FORCE)) == [
        "PitchCornerContactByForce", "SlideToRailByForce", "TouchRail", "TouchRail", "FitRailLine", "SlideToRailByForce",
        "LiftOffRailsByForce", "LevelOverSeat", "LowerIntoOpeningByForce", "SettleAgainstRailByForce",
        "SettleAgainstRailByForce", "CheckHeight", "ProbeRailByForce", "ProbeRailByForce"]


def test_the_force_only_squaring_is_a_sub_tree_and_the_motion_one_a_behaviour() -> None:
    force = build_tree("exploratory", FORCE)
    assert _phase(force, "SquareToRailByTouches") == ["TouchRail", "TouchRail", "FitRailLine"]
    assert [n.name for n in force.iterate() if n.name.startswith("TouchRail")] == ["TouchRail 1", "TouchRail 2"]
    motion = build_tree("exploratory", MOTION)
    square = next(n for n in motion.iterate() if n.name == "SquareToRail")
    assert isinstance(square, SquareToRail) and not square.children
    with pytest.raises(ValueError, match="SquareToRail is written for 'motion\\+force'.*no 'force' counterpart"):
        for_sensing(SquareToRail, "force")


@pytest.mark.parametrize("params", [MOTION, FORCE], ids=["motion+force", "force"])
def test_rotate_into_place_and_verify_are_phases_of_steps(params) -> None:
    root = build_tree("exploratory", params)
    by_force = params.contact_sensing == "force"
    suffix = "ByForce" if by_force else ""
    assert _phase(root, "RotateIntoPlace") == [f"LiftOffRails{suffix}", "LevelOverSeat", f"LowerIntoOpening{suffix}",
                                               f"SettleAgainstRail{suffix}", f"SettleAgainstRail{suffix}"]
    assert _phase(root, "VerifySeated") == ["CheckHeight", f"ProbeRail{suffix}", f"ProbeRail{suffix}"]
    timeouts = {n.name for n in root.iterate() if n.name.endswith(" timeout")}
    assert {"RotateIntoPlace timeout", "VerifySeated timeout"} <= timeouts  # one timeout around each phase


@pytest.mark.parametrize("tree", sorted(TREES))
@pytest.mark.parametrize("params", [MOTION, FORCE], ids=["motion+force", "force"])
def test_every_behaviour_is_of_the_trees_mode_or_of_none(tree, params) -> None:
    root = build_tree(tree, params)
    modes = {n.name: n.SENSING for n in root.iterate() if isinstance(n, ArmSkill)}
    assert set(modes.values()) <= {None, params.contact_sensing}, modes
    assert params.contact_sensing in modes.values()


def test_the_pairs_are_the_same_behaviour_for_the_two_modes() -> None:
    for motion, force in SENSING_VARIANTS.items():
        assert issubclass(motion, MotionAndForce) and issubclass(force, ForceOnly), (motion, force)
        assert motion.SENSING == "motion+force" and force.SENSING == "force"
        # the same constructor (the builders and the XML importer make either from the same settings)
        assert inspect.signature(motion) == inspect.signature(force), (motion, force)
        assert for_sensing(motion, "force") is force and for_sensing(force, "motion+force") is motion
        assert for_sensing(motion, "motion+force") is motion and for_sensing(force, "force") is force
    with pytest.raises(ValueError, match="contact_sensing: expected one of force, motion\\+force"):
        for_sensing(skills.SlideToRail, "psychic")
    assert for_sensing(skills.LevelOverSeat, "force") is skills.LevelOverSeat  # needs neither: serves both


def test_no_behaviour_reads_the_sensing_flag() -> None:
    src = Path(skills.__file__).parent
    for path in sorted(src.glob("*.py")):
        if path.name in ("params.py", "__init__.py", "context.py"):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                assert node.attr not in ("contact_sensing", "senses_motion"), f"{path.name}:{node.lineno} reads it"
    for cls in {type(n) for t in TREES for p in (MOTION, FORCE) for n in build_tree(t, p).iterate()}:
        if issubclass(cls, ArmSkill):
            assert "contact_sensing" not in skill_parameters(cls), cls  # so it is no port nor picture parameter


def test_the_steps_of_a_phase_share_one_context_and_phases_do_not() -> None:
    root = build_tree("exploratory", FORCE)
    contexts = {}
    for name in ("SquareToRailByTouches", "RotateIntoPlace", "VerifySeated"):
        node = next(n for n in root.iterate() if n.name == name)
        ctx = {id(c.context) for c in node.children}
        assert len(ctx) == 1, name
        contexts[name] = ctx.pop()
    assert len(set(contexts.values())) == 3
    lone = [n for n in root.iterate() if isinstance(n, ArmSkill) and not isinstance(n, PhaseStep)]
    assert len({id(n.context) for n in lone}) == len(lone)  # a skill alone has its own


class _Sample:
    """A stand-in arm sample: only its identity matters to the hand-over."""


class _Step(PhaseStep):
    def __init__(self, name: str, log: list, ticks: int) -> None:
        super().__init__(name)
        self.log, self.ticks = log, ticks

    def initialise(self) -> None:
        super().initialise()
        self.n = 0
        self.log.append((self.name, "start"))

    def update(self) -> Status:
        if self.taking_over():
            self.log.append((self.name, "waits"))
            return Status.RUNNING
        self.n += 1
        self.log.append((self.name, "acts"))
        return Status.SUCCESS if self.n >= self.ticks else Status.RUNNING


def test_a_step_started_by_a_hand_over_decides_on_the_next_sample_the_first_at_once() -> None:
    py_trees.blackboard.Blackboard.clear()
    bb = py_trees.blackboard.Client(name="test", namespace=NAMESPACE)
    bb.register_key(key=KEYS.SAMPLE, access=py_trees.common.Access.WRITE)
    log: list = []
    seq = steps("phase", [_Step("a", log, 2), _Step("b", log, 1)])
    per_tick = []
    for _ in range(4):
        bb.set(KEYS.SAMPLE, _Sample())  # a new sample each tick, as the sensing handler writes
        seq.tick_once()
        per_tick.append(log[:])
        log.clear()
        if seq.status is not Status.RUNNING:
            break
    assert per_tick == [
        [("a", "start"), ("a", "acts")],  # the phase's first step acts on the tick it starts
        [("a", "acts"), ("b", "start"), ("b", "waits")],  # a succeeds; b starts in the same tick, decides next tick
        [("b", "acts")],
    ]
    assert seq.status is Status.SUCCESS
    # the phase again (a retry, a new run): its first step acts at once again
    bb.set(KEYS.SAMPLE, _Sample())
    seq.tick_once()
    assert log == [("a", "start"), ("a", "acts")]


def test_the_half_step_is_once_per_attempt_at_the_phase_not_per_step() -> None:
    py_trees.blackboard.Blackboard.clear()
    bb = py_trees.blackboard.Client(name="test", namespace=NAMESPACE)
    bb.register_key(key=KEYS.SAMPLE, access=py_trees.common.Access.WRITE)
    a, b = _Step("a", [], 1), _Step("b", [], 1)
    seq = steps("phase", [a, b])
    a.context.smaller_step_tried = True  # left over from an earlier attempt at the phase
    bb.set(KEYS.SAMPLE, _Sample())
    seq.tick_once()  # a starts the phase, a new attempt: the half step is available again; a succeeds, b takes over
    assert a.context.smaller_step_tried is False
    a.context.smaller_step_tried = True  # a pose refused (and the half step used) in this attempt ...
    bb.set(KEYS.SAMPLE, _Sample())
    seq.tick_once()
    assert seq.status is Status.SUCCESS
    assert b.context.smaller_step_tried is True  # ... stays used through the hand-overs, as in the stage machine
