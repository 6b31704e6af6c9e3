"""Tests of the Z-command protocol: parsing, errors, trajectories, the paper's Z-path."""

from __future__ import annotations

import math
import pickle
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from odv_env.zcommands import (
    COMMANDS,
    ZPATH_SCRIPT,
    CurveWithFixedOrientation,
    CurveWithSpin,
    SpinInPlace,
    Translate,
    TranslateWithSpin,
    ZCommandError,
    format_script,
    parse,
    trajectory,
    zpath,
)

DEG = math.pi / 180


def speed(tr, rows):
    return np.hypot(tr.velocity[rows, 0], tr.velocity[rows, 1])


# --------------------------------------------------------------------------- the Z-path


def test_zpath_script_is_the_papers_text():
    assert ZPATH_SCRIPT == (
        "translatewithspin(10,0,1,18);\n"
        "translatewithspin(0,10,1.414,54);\n"
        "translatewithspin(10,10,1,90);\n"
    )
    assert parse(ZPATH_SCRIPT) == [
        TranslateWithSpin(10, 0, 1, 18),
        TranslateWithSpin(0, 10, 1.414, 54),
        TranslateWithSpin(10, 10, 1, 90),
    ]


def test_zpath_has_3001_samples_over_30_s():
    tr = zpath()
    assert tr.n == 3001 and tr.pose.shape == tr.velocity.shape == tr.acceleration.shape == (3001, 3)
    assert tr.duration == pytest.approx(30.0) and tr.t[-1] == pytest.approx(30.0)
    np.testing.assert_allclose(tr.t, np.arange(3001) * 0.01, rtol=0, atol=0)
    assert list(tr.segment_starts) == [0, 1000, 2000]
    assert tr.dt == 0.01 and len(tr.commands) == 3


@pytest.mark.parametrize("k, x, y, deg", [(0, 0, 0, 0), (1000, 10, 0, 18), (2000, 0, 10, 54),
                                          (3000, 10, 10, 90)])
def test_zpath_corners(k, x, y, deg):
    tr = zpath()
    assert tr.t[k] == pytest.approx(k / 100)
    np.testing.assert_allclose(tr.pose[k], [x, y, deg * DEG], rtol=0, atol=1e-9)


@pytest.mark.parametrize("leg, v, omega_deg", [(0, 1.0, 1.8), (1, 1.414, 3.6), (2, 1.0, 3.6)])
def test_zpath_leg_speeds(leg, v, omega_deg):
    tr = zpath()
    rows = slice(1000 * leg, 1000 * (leg + 1))
    np.testing.assert_allclose(speed(tr, rows), v, atol=1e-3)
    np.testing.assert_allclose(tr.velocity[rows, 2], omega_deg * DEG, rtol=1e-12)
    assert not tr.acceleration.any()


def test_zpath_stops_at_the_end_and_follows_its_velocity():
    tr = zpath()
    assert not tr.velocity[-1].any()
    np.testing.assert_allclose(np.diff(tr.pose, axis=0), tr.velocity[:-1] * tr.dt, atol=1e-12)


def test_trajectory_is_read_only():
    tr = zpath()
    with pytest.raises(ValueError):
        tr.pose[0, 0] = 1.0


# --------------------------------------------------------------------------- every command


def run(script: str, start=(0.0, 0.0, 0.0), dt=0.01):
    return trajectory(script, dt=dt, start=start)


def test_translate_ends_at_target_and_keeps_orientation():
    tr = run("translate(3, 4, 2);", start=(0, 0, 0.7))
    assert tr.n == 251  # 5 m at 2 m/s = 2.5 s
    np.testing.assert_allclose(tr.pose[-1], [3, 4, 0.7], atol=1e-12)
    assert np.all(tr.pose[:, 2] == 0.7) and not tr.velocity[:, 2].any()
    np.testing.assert_allclose(speed(tr, slice(0, -1)), 2.0, rtol=1e-12)


def test_translate_with_spin_ramps_orientation_linearly():
    tr = run("translatewithspin(0, -2, 1, -45);", start=(0, 0, 0))
    np.testing.assert_allclose(tr.pose[-1], [0, -2, -45 * DEG], atol=1e-12)
    np.testing.assert_allclose(np.diff(tr.pose[:, 2]), -45 * DEG / 200, atol=1e-15)


def test_orientation_is_absolute_and_not_wrapped():
    tr = run("spininplace(350, 100);")
    assert tr.pose[-1, 2] == pytest.approx(350 * DEG)
    assert np.all(np.diff(tr.pose[:, 2]) > 0)  # went +350 deg, not -10
    tr = run("spininplace(0, 100);", start=(0, 0, 2 * math.pi))
    assert tr.pose[-1, 2] == 0 and np.all(np.diff(tr.pose[:, 2]) < 0)


def test_spin_keeps_position():
    tr = run("spininplace(-90, 45);", start=(1.5, -2, 0))
    assert tr.n == 201
    assert np.all(tr.pose[:, :2] == [1.5, -2]) and not tr.velocity[:, :2].any()
    np.testing.assert_allclose(tr.velocity[:-1, 2], -45 * DEG)
    assert tr.pose[-1, 2] == pytest.approx(-90 * DEG)


@pytest.mark.parametrize("script, fixed", [
    ("curvewithspin(1, 2, 120, 0.5, 30);", False),
    ("curvewithfixedorientation(1, 2, -270, 0.5);", True),
])
def test_arc_ends_on_rotated_radius_with_constant_radius(script, fixed):
    start = (4.0, 6.0, 0.25)
    tr = run(script, start=start)
    command = parse(script)[0]
    center = np.array([command.center_x, command.center_y])
    r0 = np.array(start[:2]) - center
    a = command.sweep * DEG
    rotated = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) @ r0
    np.testing.assert_allclose(tr.pose[-1, :2], center + rotated, atol=1e-12)
    radius = np.hypot(*(tr.pose[:, :2] - center).T)
    np.testing.assert_allclose(radius, 5.0, rtol=1e-12)
    np.testing.assert_allclose(speed(tr, slice(0, -1)), 0.5, rtol=1e-3)
    # direction of travel: counter-clockwise for positive sweep
    r = tr.pose[:-1, :2] - center
    cross = r[:, 0] * tr.velocity[:-1, 1] - r[:, 1] * tr.velocity[:-1, 0]
    assert np.all(np.sign(cross) == np.sign(command.sweep))
    # centripetal acceleration v^2 / r, towards the centre
    v = speed(tr, slice(0, -1))[:, None]
    np.testing.assert_allclose(tr.acceleration[:-1, :2], -(v**2 / 25) * r, rtol=1e-9)
    if fixed:
        assert np.all(tr.pose[:, 2] == 0.25)
    else:
        np.testing.assert_allclose(tr.pose[-1, 2], 30 * DEG, atol=1e-12)
        np.testing.assert_allclose(np.diff(tr.pose[:, 2]), np.diff(tr.pose[:, 2])[0], atol=1e-15)


def test_arc_tangent_velocity_integrates_to_the_path():
    tr = run("curvewithfixedorientation(0, 1, 360, 1);", dt=0.001)
    np.testing.assert_allclose(np.diff(tr.pose, axis=0), tr.velocity[:-1] * tr.dt, atol=1e-5)
    np.testing.assert_allclose(tr.pose[-1], [0, 0, 0], atol=1e-12)


def test_segments_chain_and_round_to_whole_periods():
    tr = run("translate(1,0,1); spininplace(90,90); translate(1,0.0051,1); "
             "curvewithspin(0,0.0051,90,1,0);")
    # 100 steps, 100 steps, 0.51 steps -> 1, (pi/2)/0.01 = 157.08 -> 157
    assert list(tr.segment_starts) == [0, 100, 200, 201]
    assert tr.n == 201 + 157 + 1
    corners = [[1, 0, 0], [1, 0, math.pi / 2], [1, 0.0051, math.pi / 2]]
    np.testing.assert_allclose(tr.pose[tr.segment_starts[1:]], corners, atol=1e-12)
    np.testing.assert_allclose(tr.pose[-1], [0, 1.0051, 0], atol=1e-12)
    # effective speed within dt / (2 * duration) of the commanded one
    np.testing.assert_allclose(speed(tr, slice(201, 358)), 1, rtol=0.01 / (2 * 1.57))


def test_dt_changes_sampling_not_path():
    tr = trajectory(ZPATH_SCRIPT, dt=0.05)
    assert tr.n == 601 and list(tr.segment_starts) == [0, 200, 400]
    np.testing.assert_allclose(tr.pose[-1], [10, 10, math.pi / 2], atol=1e-12)


def test_trajectory_accepts_commands_and_keeps_them():
    commands = [Translate(1, 0, 1), SpinInPlace(45, 45)]
    tr = trajectory(commands)
    assert tr.commands == tuple(commands)
    assert trajectory(format_script(commands)).pose.tolist() == tr.pose.tolist()


@pytest.mark.parametrize("dt", [0, -0.01, math.nan, math.inf])
def test_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        trajectory(ZPATH_SCRIPT, dt=dt)


def test_bad_start():
    with pytest.raises(ValueError, match="start"):
        trajectory(ZPATH_SCRIPT, start=(0, math.nan, 0))


# --------------------------------------------------------------------------- syntax


def test_case_spaces_comments_and_several_per_line():
    text = (
        "# the Z-path, written loosely\n"
        "TranslateWithSpin ( 10 , 0 , 1 , 18 ) ; TRANSLATE_WITH_SPIN(0,10,\n"
        "   1.414, 54);   # second leg\n"
        "\ttranslate-with-spin(1e1,+10.,1.0,9e1)\n"
        ";"
    )
    assert parse(text) == parse(ZPATH_SCRIPT)


def test_every_name_and_alias():
    for name, cls in COMMANDS.items():
        n = len(cls.arguments())
        args = ",".join(["1"] * n)
        assert type(parse(f"{name}({args});")[0]) is cls
        assert type(parse(f"{name.upper()}({args});")[0]) is cls
    assert parse("spin_in_place(1,1); Spin-In-Place(1,1);") == [SpinInPlace(1, 1)] * 2


def test_empty_script_is_an_empty_list_but_not_a_trajectory():
    assert parse("") == [] and parse("  # nothing\n\n") == []
    with pytest.raises(ZCommandError, match="no commands"):
        trajectory("# nothing\n")


def test_source_locations_are_kept_and_ignored_by_equality():
    commands = parse("translate(1,0,1);\n  spininplace(9, 9); translate(2,0,1);")
    assert [c.source for c in commands] == [(1, 1), (2, 3), (2, 22)]
    assert commands[0] == Translate(1, 0, 1) and hash(commands[0]) == hash(Translate(1, 0, 1))


def test_commands_check_their_own_arguments():
    with pytest.raises(ZCommandError, match="velocity must be > 0"):
        Translate(1, 0, 0)
    with pytest.raises(ZCommandError, match="finite"):
        SpinInPlace(math.inf, 1)
    with pytest.raises(ZCommandError, match="sweep must not be zero"):
        CurveWithFixedOrientation(0, 0, 0, 1)
    with pytest.raises(TypeError):
        Translate("1", 0, 1)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("text, line, column, match", [
    ("translate(1,0,1);\n\nfoo(1);", 3, 1, r"unknown command 'foo' \(expected one of translate,"),
    ("translate(1,0,1);  translate(1,2);", 1, 20, r"translate takes 3 arguments .* got 2"),
    ("spininplace(1,2,3);", 1, 1,
     r"takes 2 arguments \(final_orientation, angular_velocity\), got 3"),
    ("spininplace();", 1, 1, r"got 0"),
    ("translate(1,\n  x2,1);", 2, 3, r"argument 2 of translate: 'x2' is not a number"),
    ("translate(1,0,1);\rtranslate(1,0,-1);", 2, 15, r"velocity must be > 0"),  # a bare CR breaks lines too
    ("translate(1,0,1);\r\n\r\ntranslate(1,0,-1);", 3, 15, r"velocity must be > 0"),  # CRLF is one break
    ("# start\rtranslate(1,0,-1);", 2, 15, r"velocity must be > 0"),  # a comment ends at a bare CR
    ("translate(1,0x1,1);", 1, 13, r"'0x1' is not a number"),
    ("translate(1,0,NaN);", 1, 15, r"velocity must be a finite number, got nan"),
    ("translate(-inf,0,1);", 1, 11, r"final_x must be a finite number, got -inf"),
    ("translate(1e999,0,1);", 1, 11, r"final_x must be a finite number, got inf"),
    ("translate(1,0,0);", 1, 15, r"velocity must be > 0 m/s, got 0"),
    ("curvewithspin(1,0,90,-2,0);", 1, 22, r"velocity must be > 0 m/s, got -2"),
    ("spininplace(90,-5);", 1, 16, r"angular_velocity must be > 0 deg/s, got -5"),
    ("curvewithspin(1,0,0,1,0);", 1, 19, r"sweep must not be zero"),
    ("translate(1,0,1)\ntranslate(2,0,1);", 1, 17, r"missing ';' after translate"),
    ("translate(1,0,1)", 1, 17, r"missing ';'"),
    ("translate 1,0,1);", 1, 11, r"expected '\(' after 'translate', found '1'"),
    ("translate(1,0,1;", 1, 16, r"expected ',' or '\)' after argument 3 of translate, found ';'"),
    ("translate(1,0,1", 1, 16, r"found end of script"),
    ("translate(1,,1);", 1, 13, r"expected argument 2 of translate, found ','"),
    ("translate(1,0,1,);", 1, 17, r"expected argument 4 of translate, found '\)'"),
    ("translate(1 0,1);", 1, 13, r"expected ',' or '\)' after argument 1 of translate, found '0'"),
    ("translate(1,0,1);;", 1, 18, r"expected a command name, found ';'"),
    ("translate(1,0,1); $", 1, 19, r"expected a command name, found '\$'"),
    ("\n  3translate(1,0,1);", 2, 3, r"expected a command name, found '3'"),
    ("translate€(1,0,1);", 1, 10, r"expected '\(' after 'translate', found '€'"),
])
def test_parse_errors_name_line_and_column(text, line, column, match):
    with pytest.raises(ZCommandError, match=match) as info:
        parse(text)
    error = info.value
    assert (error.line, error.column) == (line, column)
    assert str(error).startswith(f"line {line}, column {column}: ")
    assert isinstance(error, ValueError) and error.problem in str(error)


@pytest.mark.parametrize("text, line, column, match", [
    ("translate(1,0,1);\ntranslate(1,0,2);", 2, 1, r"translate \(command 2\): goes nowhere"),
    ("translatewithspin(0,0,1,90);", 1, 1, r"goes nowhere.*use spininplace"),
    ("translate(1,0,1); spininplace(0,10);", 1, 19, r"spininplace \(command 2\): goes nowhere"),
    ("translate(1,0,1);\n curvewithspin(1,0,90,1,0);", 2, 2, r"zero radius"),
    ("curvewithfixedorientation(1,0,1e-300,1);", 1, 1, r"goes nowhere"),
    ("translate(1e300,0,1e-300);", 1, 1, r"exceed max_steps"),
])
def test_trajectory_errors_name_the_command(text, line, column, match):
    with pytest.raises(ZCommandError, match=match) as info:
        trajectory(text)
    assert (info.value.line, info.value.column) == (line, column)


def test_error_without_source_and_pickling():
    with pytest.raises(ZCommandError) as info:
        trajectory([Translate(1, 0, 1), Translate(1, 0, 1)])
    assert info.value.line is None
    assert str(info.value).startswith("translate (command 2): goes nowhere")
    error = ZCommandError("oops", 2, 7)
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.problem, copy.line, copy.column, str(copy)) == ("oops", 2, 7, str(error))


# --------------------------------------------------------------------------- properties

finite = st.floats(-1e6, 1e6, allow_nan=False)
any_float = st.floats(allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=0, exclude_min=True, allow_infinity=False)
nonzero = any_float.filter(lambda v: v != 0)


def commands_of(number, speed, sweep):
    return st.one_of(
        st.builds(Translate, number, number, speed),
        st.builds(TranslateWithSpin, number, number, speed, number),
        st.builds(CurveWithSpin, number, number, sweep, speed, number),
        st.builds(CurveWithFixedOrientation, number, number, sweep, speed),
        st.builds(SpinInPlace, number, speed),
    )


@given(st.lists(commands_of(any_float, positive, nonzero), max_size=6))
def test_format_script_round_trips(commands):
    text = format_script(commands)
    assert parse(text) == commands
    assert format_script(parse(text)) == text


@settings(max_examples=200)
@given(st.lists(commands_of(any_float, positive, nonzero), max_size=4),
       st.tuples(any_float, any_float, any_float))
def test_any_valid_commands_sample_or_raise_zcommanderror(commands, start):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            tr = trajectory(commands, start=start, max_steps=10_000)
        except ZCommandError:
            return
    assert np.isfinite(tr.pose).all() and np.isfinite(tr.velocity).all()


def test_format_script_of_the_zpath_is_the_paper_text():
    assert format_script(parse(ZPATH_SCRIPT)) == ZPATH_SCRIPT


reasonable = commands_of(st.floats(-20, 20).map(lambda v: round(v, 2)), st.floats(0.2, 5),
                         st.floats(-400, 400).filter(lambda v: abs(v) > 1))


@settings(max_examples=60, deadline=None)
@given(st.lists(reasonable, min_size=1, max_size=4))
def test_random_scripts_are_continuous_and_end_where_they_say(commands):
    try:
        tr = trajectory(commands, dt=0.01, max_steps=200_000)
    except ZCommandError as error:
        # the refusals a valid command list may meet: a degenerate command, or a path longer than
        # max_steps (slow speeds over long arcs: 0.2 m/s round a 28 m radius through 400 degrees)
        assert any(why in error.problem for why in ("goes nowhere", "zero radius", "exceed max_steps")), error
        return
    steps = np.diff(np.append(tr.segment_starts, tr.n - 1))
    assert np.all(steps >= 1) and tr.segment_starts[0] == 0
    # no jumps: each step moves by at most the segment's speed times dt (chord <= arc)
    move = np.hypot(*np.diff(tr.pose[:, :2], axis=0).T)
    assert np.all(move <= speed(tr, slice(0, -1)) * tr.dt * (1 + 1e-9) + 1e-12)
    last = commands[-1]
    if hasattr(last, "final_x"):
        np.testing.assert_allclose(tr.pose[-1, :2], [last.final_x, last.final_y], atol=1e-12)
    if hasattr(last, "final_orientation"):
        assert tr.pose[-1, 2] == pytest.approx(last.final_orientation * DEG)
    assert not tr.velocity[-1].any() and not tr.acceleration[-1].any()


# --------------------------------------------------------------------------- fuzzing

def must_parse_or_raise(text: str) -> None:
    """Parse ``text`` and sample it; every error must name a line and column inside the text."""
    lines = re.split("\r\n|\r|\n", text.removeprefix("\ufeff"))  # LF, CR and CRLF break lines
    try:
        commands = parse(text)
    except ZCommandError as error:
        assert 1 <= error.line <= len(lines) and 1 <= error.column <= len(lines[error.line - 1]) + 1
        assert str(error).startswith(f"line {error.line}, column {error.column}: ")
        return
    try:
        trajectory(commands, max_steps=10_000)
    except ZCommandError as error:
        if not commands:  # an empty script: no command to point at
            assert error.line is None and error.column is None
            return
        # The trajectory's errors point at the command that fails: where it starts in the script.
        assert (error.line, error.column) in {(c.source.line, c.source.column) for c in commands}
        assert str(error).startswith(f"line {error.line}, column {error.column}: ")


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.text())
def test_any_text_parses_or_raises_zcommanderror(text):
    must_parse_or_raise(text)


script_alphabet = st.sampled_from(
    list("translatewithspincurvefixedorientation_-(),;.#+eE0123456789 \n\t")
    + ["nan", "inf", "1e999", "\x00", "é"]
)


@settings(max_examples=300)
@given(st.lists(script_alphabet, max_size=60).map("".join))
def test_near_script_text_parses_or_raises_zcommanderror(text):
    must_parse_or_raise(text)


def scripts():
    """Valid scripts, loosely formatted: random case, spacing, separators and comments."""
    space = st.sampled_from(["", " ", "\n", "\t", "  # note\n"])
    command = commands_of(st.floats(-50, 50).map(lambda v: round(v, 3)), st.floats(0.1, 10),
                          st.floats(-720, 720).filter(lambda v: v != 0))

    @st.composite
    def one(draw):
        c = draw(command)
        name = "".join(ch.upper() if draw(st.booleans()) else ch for ch in c.name)
        args = [f"{draw(space)}{v!r}{draw(space)}" for v in c.values]
        return f"{name}{draw(space)}({','.join(args)}){draw(space)};{draw(space)}"

    return st.lists(one(), min_size=1, max_size=4).map("".join)


@st.composite
def mutated_scripts(draw):
    text = draw(scripts())
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(text)))
        kind = draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        piece = draw(st.one_of(script_alphabet, st.characters()))
        if kind == "delete":
            text = text[:i] + text[i + 1:]
        elif kind == "insert":
            text = text[:i] + piece + text[i:]
        elif kind == "replace":
            text = text[:i] + piece + text[i + 1:]
        else:
            j = draw(st.integers(i, len(text)))
            text = text[:i] + text[i:j] * 2 + text[j:]
    return text


@settings(max_examples=100)
@given(scripts())
def test_loose_valid_scripts_parse(text):
    assert len(parse(text)) == text.count(";")


@settings(max_examples=300)
@given(mutated_scripts())
def test_mutated_scripts_parse_or_raise_zcommanderror(text):
    must_parse_or_raise(text)
