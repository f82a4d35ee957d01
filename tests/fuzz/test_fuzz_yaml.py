"""Fuzzing the YAML inputs: the robot model (``load_model``: ``ModelError``), model overlays (``load_overlay``:
``OverlayError``) and tree parameter configs (``load_params``: ``ModelError``; ``trials --config``: ValueError);
the CLI refuses each bad file with exit 2 and one line."""

from __future__ import annotations

import functools
import math
from importlib import resources

import yaml
from fuzzlib import WEIRD_YAML, Fuzz, assert_cli_error, bounded, documented, dump_yaml, input_file, mutated_bytes, \
    mutated_text, mutated_tree, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.discrepancy.overlay import OverlayError, load_overlay
from autoinsert.robot.model import ModelError, NominalModel, default_model, load_model
from autoinsert.skills.params import KINEMATIC_DEFAULTS, InsertionParams
from autoinsert.trees.registry import load_params


@functools.cache
def model_text() -> str:
    return resources.files("autoinsert.data").joinpath("titan2_nominal.yaml").read_text()


OVERLAY_TEXT = """\
format: autoinsert-model-overlay
version: 1
nominal_model: schilling_titan2
effects:
  - {id: joint_offset, where: 3, value: 0.0061}
  - {id: link_length, where: 2, value: -0.002, stderr: 0.0001}
  - {id: joint_compliance, where: 2, value: 1.0e-6}
  - {id: base_tilt, where: x, value: 0.001}
  - {id: tool_offset, where: x, value: 0.004}
  - {id: sensor_bias, where: fz, value: 2.5}
  - {id: payload_mass, where: "\u2013", payload: plate, value: 1.2}
  - {id: payload_com, where: z, payload: plate, value: 0.01}
  - {id: sensor_rotation, where: y, value: 0.002}
  - {id: joint_offset_sum, where: "2+3+4", value: 0.001}
notes: [found by the fuzz seed]
"""

PARAMS_TEXT = yaml.safe_dump({**KINEMATIC_DEFAULTS, "roll_deg": 2.0, "max_attempts": 3, "touch_force_n": 40.0},
                             sort_keys=False)


def yaml_bytes(seed: str) -> st.SearchStrategy[bytes]:
    return st.one_of(
        st.binary(max_size=300),
        st.sampled_from(WEIRD_YAML),
        mutated_text(seed),
        mutated_bytes(seed.encode()),
        mutated_tree(yaml.safe_load(seed)).map(dump_yaml),
        mutated_tree(yaml.safe_load(seed)).map(dump_yaml).flatmap(mutated_bytes),
    )


# -- the model ----------------------------------------------------------------------------------------------
def check_model(data: bytes) -> None:
    with input_file(data, "model.yaml") as p, unchanged(p), bounded():
        with documented(ModelError) as err:
            model = load_model(p)
        if not err:
            assert isinstance(model, NominalModel) and len(model.joints) == 6
            assert all(math.isfinite(v) for j in model.joints for v in (*j.origin_xyz_m, j.lower_rad, j.upper_rad))


def check_cli_model(data: bytes) -> None:
    with input_file(data, "model.yaml") as p, unchanged(p):
        assert_cli_error(["robot", "fk", "0", "0", "0", "0", "0", "0", "--json", "--model", str(p)], allowed=(0,))


# -- overlays -----------------------------------------------------------------------------------------------
def check_overlay(data: bytes) -> None:
    with input_file(data, "overlay.yaml") as p, unchanged(p), bounded():
        with documented(OverlayError, names=str(p)) as err:
            overlay = load_overlay(p, default_model())
        if not err:
            assert all(math.isfinite(e.value) for e in overlay.effects)


def check_cli_overlay(data: bytes) -> None:
    """``discrepancy LOG --model OVERLAY`` with a log of one row: refused whatever the overlay holds."""
    with input_file(data, "overlay.yaml") as p:
        log = p.parent / "sub" / "log.csv"
        log.parent.mkdir()
        log.write_text("q1,q2,q3,q4,q5,q6,payload,x,y,z\n0,0,0,0,0,0,plate,1,0,0\n")
        with unchanged(p):
            assert_cli_error(["discrepancy", str(log), "--report", str(log.parent / "r.json"), "--model", str(p)])


# -- tree parameters ----------------------------------------------------------------------------------------
def check_params(data: bytes) -> None:
    with input_file(data, "params.yaml") as p, unchanged(p), bounded():
        for backend in (None, "kinematic"):
            with documented(ModelError) as err:
                params = load_params(p, backend)
            if not err:
                assert isinstance(params, InsertionParams)


def check_cli_params(data: bytes) -> None:
    with input_file(data, "params.yaml") as p, unchanged(p):
        assert_cli_error(["tree", "show", "exploratory", "--config", str(p)], allowed=(0,))
        # trials --config FILE: a store in a folder that does not exist, so no campaign ever runs
        assert_cli_error(["trials", "exploratory", "--n", "1", "--config", str(p), "--no-progress",
                          "--store", str(p.parent / "no-such-folder" / "t.db")])


FUZZ = [
    Fuzz("model YAML", "load_model", lambda: yaml_bytes(model_text()), check_model),
    Fuzz("model YAML", "cli robot fk --model", lambda: yaml_bytes(model_text()), check_cli_model),
    Fuzz("overlay YAML", "load_overlay", lambda: yaml_bytes(OVERLAY_TEXT), check_overlay),
    Fuzz("overlay YAML", "cli discrepancy --model", lambda: yaml_bytes(OVERLAY_TEXT), check_cli_overlay),
    Fuzz("tree parameter YAML", "load_params", lambda: yaml_bytes(PARAMS_TEXT), check_params),
    Fuzz("tree parameter YAML", "cli tree show/trials --config", lambda: yaml_bytes(PARAMS_TEXT), check_cli_params),
]


@given(yaml_bytes(model_text()))
def test_fuzz_load_model(data):
    check_model(data)


@given(yaml_bytes(model_text()))
def test_fuzz_cli_model(data):
    check_cli_model(data)


@given(yaml_bytes(OVERLAY_TEXT))
def test_fuzz_load_overlay(data):
    check_overlay(data)


@given(yaml_bytes(OVERLAY_TEXT))
def test_fuzz_cli_overlay(data):
    check_cli_overlay(data)


@given(yaml_bytes(PARAMS_TEXT))
def test_fuzz_load_params(data):
    check_params(data)


@given(yaml_bytes(PARAMS_TEXT))
def test_fuzz_cli_params(data):
    check_cli_params(data)


def test_seed_yaml_files_are_valid():
    with input_file(model_text().encode(), "m.yaml") as p:
        assert load_model(p).name == "schilling_titan2"
    with input_file(OVERLAY_TEXT.encode(), "o.yaml") as p:
        assert len(load_overlay(p, default_model()).effects) == 10
    with input_file(PARAMS_TEXT.encode(), "p.yaml") as p:
        assert load_params(p).max_attempts == 3


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import pytest  # noqa: E402

from fuzzlib import assert_sentence  # noqa: E402


def _loaders():
    return ((load_model, ModelError), (lambda p: load_overlay(p, default_model()), OverlayError),
            (load_params, ModelError))


def test_defect_yaml_error_spans_lines():
    """PyYAML's message (the problem, then the marks with the offending line and a caret) became a
    multi-line error; now one line with the line and column."""
    for load, error in _loaders():
        with input_file(b"a: b: c\n", "x.yaml") as p:
            with pytest.raises(error) as exc:
                load(p)
            assert_sentence(exc.value, names=str(p))
            assert "mapping values are not allowed here at line 1, column 5" in str(exc.value)


def test_defect_yaml_error_spans_lines_in_trials_and_discrepancy():
    """The same through ``trials --config FILE`` and ``discrepancy --model FILE``, which read the YAML first."""
    with input_file(b"a: b: c\n", "x.yaml") as p:
        assert_cli_error(["trials", "exploratory", "--config", str(p), "--store", str(p.parent / "no" / "t.db")])
        log = p.parent / "sub" / "log.csv"
        log.parent.mkdir()
        log.write_text("q1,q2,q3,q4,q5,q6,payload,x,y,z\n0,0,0,0,0,0,plate,1,0,0\n")
        assert_cli_error(["discrepancy", str(log), "--report", str(log.parent / "r.json"), "--model", str(p)])


def test_defect_non_utf8_model_and_tree_config():
    """A file that is not UTF-8 text raised UnicodeDecodeError from load_model and load_params."""
    for load, error in _loaders():
        with input_file(b"name: \xff\xfe\n", "x.yaml") as p:
            with pytest.raises(error) as exc:
                load(p)
            assert_sentence(exc.value, names=str(p))


def test_defect_deeply_nested_yaml():
    """700 nested lists made PyYAML's composer raise RecursionError."""
    for load, error in _loaders():
        with input_file(b"[" * 700 + b"]" * 700, "x.yaml") as p:
            with pytest.raises(error, match="nested too deeply"):
                load(p)


def test_defect_yaml_number_of_5000_digits():
    """An integer of 5000 digits made PyYAML raise ValueError (Python's limit on int conversion)."""
    for load, error in _loaders():
        with input_file(b"version: 1" + b"0" * 5000 + b"\n", "x.yaml") as p:
            with pytest.raises(error) as exc:
                load(p)
            assert_sentence(exc.value, names=str(p))


def test_defect_overlay_effect_id_not_a_string():
    """An effect id that is a list raised TypeError (unhashable) instead of OverlayError."""
    with input_file(b"effects:\n  - {id: [joint_offset], where: 1, value: 0.1}\n", "o.yaml") as p:
        with pytest.raises(OverlayError, match="unknown effect id"):
            load_overlay(p, default_model())


def test_defect_trials_config_yaml_aliases_hang():
    """``trials --config FILE`` turned the YAML into JSON, expanding aliases: nine levels of nine aliases made a
    list of 130 million items (a hang, then the memory); a tree parameter that is a list is now refused."""
    with input_file(WEIRD_YAML[1], "params.yaml") as p:
        with bounded(10.0, "trials --config with aliases"):
            assert_cli_error(["trials", "exploratory", "--config", str(p), "--store", str(p.parent / "no" / "t.db")])


def test_defect_trials_config_error_quotes_whole_config():
    """A refused ``trials --config`` quoted the whole configuration as JSON: a line of 4000 characters for a large
    one (the fuzzing's was 400 mappings deep; this one has a long value)."""
    large = "roll_deg: 2\nnote: " + "x" * 4000 + "\n"
    with input_file(large.encode(), "params.yaml") as p:
        assert_cli_error(["trials", "exploratory", "--config", str(p), "--store", str(p.parent / "no" / "t.db")])


def test_defect_tree_config_keys_of_mixed_types():
    """A tree config with a number key beside a name (``1: one`` and ``zz: two``) made sorting the unknown keys
    raise TypeError, a traceback from ``tree show --config``."""
    with input_file(b"1: one\nzz: two\n", "params.yaml") as p:
        with pytest.raises(ModelError) as exc:
            load_params(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["tree", "show", "exploratory", "--config", str(p)])


def _overlay_with(edit) -> bytes:
    doc = yaml.safe_load(OVERLAY_TEXT)
    edit(doc)
    return yaml.safe_dump(doc, allow_unicode=True).encode()


@pytest.mark.parametrize("edit", [
    lambda d: d["effects"][0].update(where=float("inf")),  # int(inf): OverflowError
    lambda d: d["effects"][0].update(where=float("-inf")),
    lambda d: d["effects"][3].update(value=10 ** 400),  # math.isfinite(10**400): OverflowError
    lambda d: d["effects"][3].update(value=-(10 ** 400)),
], ids=["where-inf", "where-minus-inf", "value-400-digits", "value-minus-400-digits"])
def test_defect_overlay_number_too_large(edit):
    """A joint number that was .inf, or a value of 400 digits (too large for a float), raised OverflowError out of
    load_overlay and ``discrepancy --model``; now OverlayError naming the file and the value."""
    with input_file(_overlay_with(edit), "o.yaml") as p:
        with pytest.raises(OverlayError, match="effects\\[[03]\\]: .*(where|value) must be") as exc:
            load_overlay(p, default_model())
        assert_sentence(exc.value, names=str(p))
        check_cli_overlay(p.read_bytes())


@pytest.mark.parametrize("edit", [
    lambda d: d["effects"][0].update(id="x" * 5000),
    lambda d: d["effects"][0].update(where="y" * 5000),
    lambda d: d["effects"][3].update(value=[["z" * 100] * 50] * 50),
    lambda d: d["effects"][6].update(payload="p" * 5000),
    lambda d: d.update(format="f" * 5000),
    lambda d: d["effects"].insert(0, "e" * 5000),
], ids=["id", "where", "value", "payload", "format", "effect"])
def test_defect_overlay_error_quotes_huge_value(edit):
    """A refused value of thousands of characters (an effect id, a where, a payload name) was quoted whole: an
    OverlayError of 5000 characters and more."""
    with input_file(_overlay_with(edit), "o.yaml") as p:
        with pytest.raises(OverlayError) as exc:
            load_overlay(p, default_model())
        assert_sentence(exc.value, names=str(p))
        assert len(str(exc.value)) < 400
