"""Fuzzing ``niswarm validate`` and ``niswarm check`` with mutated shipped scenarios.

Each example parses ``scenarios/*.toml``, applies a few mutations (delete a field, change
its type, extreme numbers, deep nesting, huge or unicode strings, unknown keys, or a
damaged text), writes the result and runs the command line in-process.  It must never
raise, never hang (a SIGALRM bound per example), and ``validate``'s exit code must equal
the number of problems it prints (capped at 255), with a located JSON record for each.

CI runs a bounded number of examples; ``NISWARM_FUZZ_EXAMPLES=5000`` runs more.

A second property (:func:`sectioned`) edits the sections added since (``[wind]``,
``[measurement]``, ``[radio]`` and its downlink, ``[estimator]``, ``[communication]``,
``[[failures]]``, plant parameters, controller start, rotation rates, the time grid and
``position_bound``) with values on both sides of each documented limit.  On a case
``validate`` accepts, every documented rule is checked again here, written from
docs/scenario.md and docs/realism.md, not from the validator (:func:`broken_rules`), and
``check`` must agree ("all conditions hold"): accepted-but-invalid is a failure.
``NISWARM_FUZZ_SECTION_EXAMPLES`` sets their number (CI: 40).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import signal
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from niswarm.orchestrator.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
BASES = {p.name: tomllib.loads(p.read_text()) for p in SHIPPED}
EXAMPLES = int(os.environ.get("NISWARM_FUZZ_EXAMPLES", "60"))
SECONDS_PER_EXAMPLE = 60  # a hang, not a slow example, on a loaded 2-core machine


class _Deep:
    """A value written as ``depth`` nested arrays (the serializer must not recurse on it)."""

    def __init__(self, depth: int) -> None:
        self.depth = depth


# ------------------------------------------------------------------ TOML writer (inline)
def _key(name: str) -> str:
    return json.dumps(name, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, _Deep):
        return "[" * v.depth + "]" * v.depth
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """Every top-level key as ``key = inline value`` (valid TOML for any table)."""
    return "\n".join(f"{_key(k)} = {_value(v)}" for k, v in data.items()) + "\n"


# ------------------------------------------------------------------ mutations
def _paths(data: Any, prefix: tuple = ()) -> Iterator[tuple]:
    if isinstance(data, dict):
        for k, v in data.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for k, v in enumerate(data):
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))


def _parent(data: Any, path: tuple) -> Any:
    for part in path[:-1]:
        data = data[part]
    return data


EXTREME = st.sampled_from([0, -1, 1e308, -1e308, 5e-324, -5e-324, 1e-300, 1e300, 0.0, -0.0,
                           float("inf"), float("-inf"), float("nan"), 2**63 - 1, -(2**63),
                           10**30, 0.125, 1e9, 1e10])
VALUES = st.one_of(
    EXTREME,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.booleans(),
    st.text(max_size=30),
    st.sampled_from(["", "x" * 100_000, "é∂ƒ😀\u202e\x00", "../../etc/passwd", "cf1", "T1",
                     "A", "circle", "static", "zero", "bumpless", "quadcopter"]),
    st.lists(st.floats(allow_nan=False, width=32), max_size=5),
    st.builds(dict),
    st.builds(list),
    st.builds(_Deep, st.sampled_from([2, 10, 33, 100, 600])),
)


@st.composite
def mutated(draw: st.DrawFn) -> str:
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(data))
        action = draw(st.sampled_from(["delete", "replace", "replace", "add", "duplicate"]))
        if action == "add" or not paths:
            target = data if not paths else _parent(data, draw(st.sampled_from(paths)) + ("",))
            if isinstance(target, dict):
                target[draw(st.text(min_size=1, max_size=12))] = draw(VALUES)
            elif isinstance(target, list):
                target.append(draw(VALUES))
            continue
        path = draw(st.sampled_from(paths))
        parent = _parent(data, path)
        if action == "delete":
            del parent[path[-1]]
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[path[-1]]))
        else:
            parent[path[-1]] = draw(VALUES)
    text = to_toml(data)
    damage = draw(st.sampled_from(["none", "none", "none", "truncate", "insert"]))
    if damage == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "insert":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(["[", "{", "\"", "'''", "\x00", "é", "=", "\n[[a]]\n"])) + text[at:]
    return text


# ------------------------------------------------------------------ the property
class Hang(BaseException):
    """Raised by SIGALRM; a BaseException so no ``except Exception`` can swallow it."""


@contextlib.contextmanager
def _bounded(seconds: int) -> Iterator[None]:
    def hang(*_: Any) -> None:
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def check_one(text: str) -> int | None:
    """The property: no exception, no hang, exit code = problems printed, all located.
    Returns ``check``'s exit code for a valid text (None: ``validate`` found problems)."""
    with tempfile.TemporaryDirectory() as tmp, _bounded(SECONDS_PER_EXAMPLE):
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        code, out, err = _cli(["validate", "--json", str(path)])
        assert "internal error" not in err and "Traceback" not in err, err
        problems = json.loads(out)
        assert code == min(len(problems), 255), (code, problems)
        for p in problems:
            assert p["file"] == str(path) and p["path"] and p["message"], p
        text_code, text_out, _ = _cli(["validate", str(path)])
        assert text_code == code
        assert len([line for line in text_out.splitlines() if not line.endswith(": valid")]) == len(problems)
        if code == 0:  # a valid mutant: its certificate too must come out clean
            check_code, _, check_err = _cli(["check", str(path)])
            assert check_code in (0, 1) and "internal error" not in check_err, check_err
            return check_code
    return None


@settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 200,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(text=mutated())
def test_mutated_scenarios_never_traceback(text: str) -> None:
    check_one(text)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_writer_round_trips_the_shipped_scenarios(path: Path) -> None:
    """The fuzzer's TOML writer is faithful: an unmutated scenario reads back equal."""
    assert tomllib.loads(to_toml(BASES[path.name])) == BASES[path.name]
    check_one(to_toml(BASES[path.name]))



# ------------------------------------------------------------------ the newer sections
SECTION_EXAMPLES = int(os.environ.get("NISWARM_FUZZ_SECTION_EXAMPLES", "40"))
SPEEDS = [0.0, 3.0, -4.0, 149.0, 151.0, 1e308]
DELAYS = [0, 1, 2, 3, 9, 10, 12, 100000]
PROBABILITIES = [0.0, 0.02, 0.5, 0.999]
QUAD_PARAMETERS = ["mass", "drag_xy", "drag_z", "arm", "tilt_max", "att_rate_d", "motor_tau", "imu_seed",
                   "collective_thrust_max", "init_pos.x"]
PARAMETER_VALUES = [-1.0, -0.03, 0.0, 0.027, 0.03, 0.2, 0.5, 1.0, 2.0, 1e308]


def _loss(draw: st.DrawFn) -> dict[str, Any]:
    loss = draw(st.sampled_from(["none", "bernoulli", "gilbert-elliott"]))
    out: dict[str, Any] = {"loss": loss}
    if loss == "bernoulli" or draw(st.booleans()):
        out["loss_probability"] = draw(st.sampled_from(PROBABILITIES))
    if loss == "gilbert-elliott":
        out["p_good_to_bad"] = draw(st.sampled_from([0.0, 0.01, 0.3]))
    return out


def _edit_wind(draw: st.DrawFn, data: dict[str, Any]) -> None:
    wind: dict[str, Any] = {"mean": [draw(st.sampled_from(SPEEDS)), draw(st.sampled_from(SPEEDS)), 0.0]}
    if draw(st.booleans()):
        wind["turbulence"] = "dryden"
        wind["sigma"] = [draw(st.sampled_from([0.0, 0.5, 1.0, 200.0])) for _ in range(3)]
        wind["length_scale"] = [draw(st.sampled_from([1e-9, 1e-3, 1.0, 23.05, 1e12])) for _ in range(3)]
    data["wind"] = wind


def _edit_measurement(draw: st.DrawFn, data: dict[str, Any]) -> None:
    data["measurement"] = {"delay_steps": draw(st.sampled_from(DELAYS)),
                           "position_noise_std": draw(st.sampled_from([0.0, 0.01, 0.1])),
                           "fix_every": draw(st.sampled_from([1, 2, 5]))}


def _edit_radio(draw: st.DrawFn, data: dict[str, Any]) -> None:
    radio = _loss(draw)
    if draw(st.booleans()):
        radio["downlink"] = {**_loss(draw), "delay_steps": draw(st.sampled_from(DELAYS))}
    data["radio"] = radio


def _edit_estimator(draw: st.DrawFn, data: dict[str, Any]) -> None:
    data["estimator"] = {"kind": draw(st.sampled_from(["none", "command-kalman", "imu-kalman"]))}
    if draw(st.booleans()):
        data["estimator"]["fix_std"] = 0.05
    if draw(st.booleans()):
        data["estimator"]["prediction"] = draw(st.sampled_from(["held", "interval"]))


def _edit_communication(draw: st.DrawFn, data: dict[str, Any]) -> None:
    comm: dict[str, Any] = {"mode": draw(st.sampled_from(["base-station", "decentralised"]))}
    if draw(st.booleans()):
        comm["link"] = draw(st.sampled_from([{}, {"latency_steps": 0}])) | {
            "latency_steps": draw(st.sampled_from(DELAYS[:5]))}
    data["communication"] = comm


def _edit_failures(draw: st.DrawFn, data: dict[str, Any]) -> None:
    agents = [a["name"] for a in data["agents"]] + ["nobody"]
    data["failures"] = [{"agent": draw(st.sampled_from(agents)), "t": draw(st.sampled_from([0.0, 1.0, 1.005, 1e9])),
                         "mode": draw(st.sampled_from(["motor-stop", "land"])),
                         "detection_delay": draw(st.sampled_from([0.0, 0.5, 0.003]))}]


def _edit_plant(draw: st.DrawFn, data: dict[str, Any]) -> None:
    plant = data.setdefault("plant", {})
    plant["model"] = draw(st.sampled_from(["quadcopter", "double-integrator"]))
    names = QUAD_PARAMETERS if plant["model"] == "quadcopter" else ["drag_xy", "drag_z", "init_pos.x"]
    plant["parameters"] = {draw(st.sampled_from(names)): draw(st.sampled_from(PARAMETER_VALUES))}


def _edit_rates(draw: st.DrawFn, data: dict[str, Any]) -> None:
    for group in data["groups"]:
        if group["formation"].get("kind") == "circle":
            group["formation"]["angular_rate"] = draw(st.sampled_from([0.02, -2.0, 300.0, 315.0, -1e308]))


def _edit_grid(draw: st.DrawFn, data: dict[str, Any]) -> None:
    sim = data["simulation"]
    sim["communication_step"] = draw(st.sampled_from([0.01, 0.02, 0.05, 0.125, 0.2, 5e-324]))
    sim["duration"] = draw(st.sampled_from([1e-12, 0.2, 1.0, sim["duration"]]))
    sim["integration_step"] = min(sim.get("integration_step", 0.001), sim["communication_step"])
    if draw(st.booleans()):
        sim["position_bound"] = draw(st.sampled_from([0.5, 10.0, 1e6]))


def _edit_start(draw: st.DrawFn, data: dict[str, Any]) -> None:
    data["controller"]["start"] = draw(st.sampled_from(["zero", "bumpless"]))


def _edit_position(draw: st.DrawFn, data: dict[str, Any]) -> None:
    data["agents"][0]["position"] = [draw(st.sampled_from([0.5, 20.0, 2e6])), 0.0, 0.5]


def _edit_world(draw: st.DrawFn, data: dict[str, Any]) -> None:
    data["world"] = {"ground": draw(st.booleans()),
                     "ground_height": draw(st.sampled_from([0.0, 0.395, 0.45, -1.0, 1e308]))}
    if draw(st.booleans()):
        data["agents"][0]["position"] = [0.5, 0.0, draw(st.sampled_from([0.0, -0.005, -0.02, -1e300]))]


SECTION_EDITS = [_edit_wind, _edit_measurement, _edit_radio, _edit_estimator, _edit_communication,
                 _edit_failures, _edit_plant, _edit_rates, _edit_grid, _edit_start, _edit_position]


@st.composite
def grounded(draw: st.DrawFn) -> dict[str, Any]:
    """A shipped scenario with its ``[world]`` edited (its own property, so the draws of
    :func:`sectioned` stay those they were)."""
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    _edit_world(draw, data)
    return data


@st.composite
def sectioned(draw: st.DrawFn) -> dict[str, Any]:
    """A shipped scenario (as a table) with one to three of the newer sections edited."""
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    for edit in draw(st.lists(st.sampled_from(SECTION_EDITS), min_size=1, max_size=3, unique=True)):
        edit(draw, data)
    return data


def _steps(span: float, h: float) -> float:
    return span / h if math.isfinite(span / h) else math.inf


def _whole(span: float, h: float) -> bool:
    ratio = _steps(span, h)
    return math.isfinite(ratio) and abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)


def _plants(data: dict[str, Any]) -> list[dict[str, Any]]:
    base = data.get("plant", {})
    return [a.get("plant", base) for a in data["agents"]]


def _plant_rules(data: dict[str, Any]) -> Iterator[str]:
    """docs/scenario.md [plant]: the plant's own rules (QuadcopterParams; DI drag >= 0)."""
    from niswarm.models import QuadcopterParams, QuadcopterParamsError

    for plant in _plants(data):
        if plant.get("fmu"):
            continue
        params = plant.get("parameters", {})
        if plant.get("model", "quadcopter") == "quadcopter":
            try:
                QuadcopterParams().with_overrides(**params)
            except QuadcopterParamsError as exc:
                yield f"plant.parameters: {exc}"
        elif any(params.get(k, 0.0) < 0 for k in ("drag_xy", "drag_z")):
            yield "plant.parameters: a negative double-integrator drag"


def _wind_rules(data: dict[str, Any], h: float) -> Iterator[str]:
    """docs/scenario.md limits: wind speed and sigma <= 150 m/s; L/V in [0.01 h, 1e9 s]."""
    wind = data.get("wind", {})
    mean = wind.get("mean", [0.0, 0.0, 0.0])
    if math.hypot(*mean) > 150.0:
        yield "wind.mean over 150 m/s"
    if wind.get("turbulence") == "dryden":
        speed = math.hypot(mean[0], mean[1])
        sigma = wind.get("sigma", [0.0, 0.0, 0.0])
        if speed == 0 or max(sigma) > 150.0 or not any(sigma):
            yield "wind: Dryden needs a horizontal mean and 0 < sigma <= 150 m/s"
        for s_j, L in zip(sigma, wind.get("length_scale", [23.05, 23.05, 3.048])):
            if s_j > 0 and speed > 0 and not 0.01 * h <= L / speed <= 1e9:
                yield f"wind.length_scale: L / V = {L / speed:g} s"


def _mode_rules(data: dict[str, Any]) -> Iterator[str]:
    """docs/scenario.md [communication]: each mode's settings only in that mode."""
    comm = data.get("communication", {})
    if comm.get("mode", "base-station") == "base-station":
        if "link" in comm or "links" in comm:
            yield "communication.link in base-station mode"
    else:
        if "radio" in data and {k: v for k, v in data["radio"].items() if k != "downlink"}:
            yield "[radio] in decentralised mode"
        if data.get("radio", {}).get("downlink"):
            yield "radio.downlink in decentralised mode"
        if data.get("measurement", {}).get("delay_steps", 0):
            yield "measurement.delay_steps in decentralised mode"
        if data.get("failures"):
            yield "failures in decentralised mode"


def _grid_rules(data: dict[str, Any]) -> Iterator[str]:
    """docs/scenario.md limits and [simulation]: a whole number (>= 1) of steps, delays
    shorter than the run, rotation below pi / h, agents inside position_bound, failures on
    the grid inside the run."""
    sim = data["simulation"]
    h, duration, t0 = sim.get("communication_step", 0.01), sim["duration"], sim.get("start_time", 0.0)
    n = _steps(duration, h)
    if not _whole(duration, h) or round(n) < 1 or n > 1e9:
        yield f"simulation.duration: {n:g} steps"
        return
    for delay in (data.get("measurement", {}).get("delay_steps", 0),
                  data.get("radio", {}).get("downlink", {}).get("delay_steps", 0),
                  data.get("communication", {}).get("link", {}).get("latency_steps", 0)):
        if delay >= round(n):
            yield f"a latency of {delay} steps in a run of {round(n)}"
    for group in data["groups"]:
        rate = group["formation"].get("angular_rate", 0.0) if group["formation"].get("kind") == "circle" else 0.0
        if not abs(rate) < math.pi / h:
            yield f"angular_rate {rate:g} at h = {h:g} s"
    bound = sim.get("position_bound", 1e6)
    if any(math.hypot(*a["position"]) > bound for a in data["agents"]):
        yield "an agent starts beyond position_bound"
    names = {a["name"] for a in data["agents"]}
    for failure in data.get("failures", []):
        if failure["agent"] not in names or not t0 <= failure["t"] < t0 + duration \
                or not _whole(failure["t"] - t0, h) or not _whole(failure.get("detection_delay", 0.0), h):
            yield f"failure {failure}"
    yield from _wind_rules(data, h)
    yield from _world_rules(data)


def _world_rules(data: dict[str, Any]) -> Iterator[str]:
    """docs/scenario.md [world]: with the ground, no agent starts more than 1 cm below it."""
    world = data.get("world", {})
    if world.get("ground", True):
        floor = world.get("ground_height", 0.0)
        if any(a["position"][2] < floor - 0.01 for a in data["agents"]):
            yield "an agent starts below the ground"


IMU_PLANTS = ("quadcopter", "crazyflie")  # the built-in plants with imu.acc.* and imu.gyro.* outputs


def _estimator_rules(data: dict[str, Any]) -> Iterator[str]:
    """docs/scenario.md [estimator]: IMU filter on quadcopters; a fix noise for a filter;
    ``prediction`` other than held for imu-kalman only."""
    kind = data.get("estimator", {}).get("kind", "none")
    if kind == "imu-kalman" and any(p.get("model", "quadcopter") not in IMU_PLANTS and not p.get("fmu")
                                    for p in _plants(data)):
        yield "imu-kalman without IMU outputs"
    noise = data.get("measurement", {}).get("position_noise_std", 0.0)
    if kind != "none" and noise == 0 and "fix_std" not in data.get("estimator", {}):
        yield "a Kalman filter without a fix noise"
    if kind == "command-kalman" and data.get("measurement", {}).get("fix_every", 1) > 1:
        yield "command-kalman with fix_every > 1"
    if kind != "imu-kalman" and data.get("estimator", {}).get("prediction", "held") != "held":
        yield "a prediction rule for a filter other than imu-kalman"


def broken_rules(data: dict[str, Any]) -> list[str]:
    """The documented rules an accepted scenario table breaks (empty: none)."""
    return [*_plant_rules(data), *_mode_rules(data), *_grid_rules(data), *_estimator_rules(data)]


def check_accepted(data: dict[str, Any]) -> None:
    """The property of :func:`sectioned` cases: no traceback; accepted means every documented
    rule holds and ``check`` says "all conditions hold" (one verdict)."""
    text = to_toml(data)
    check_code = check_one(text)
    if check_code is not None:  # accepted
        assert broken_rules(data) == [], text
        assert check_code == 0, text  # validate's verdict is check's


@settings(max_examples=SECTION_EXAMPLES, deadline=None, derandomize=SECTION_EXAMPLES <= 200,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=sectioned())
def test_newer_sections_accepted_only_when_every_documented_rule_holds(data: dict[str, Any]) -> None:
    check_accepted(data)


@settings(max_examples=max(10, SECTION_EXAMPLES // 2), deadline=None, derandomize=SECTION_EXAMPLES <= 200,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=grounded())
def test_the_world_accepted_only_when_every_documented_rule_holds(data: dict[str, Any]) -> None:
    check_accepted(data)


@pytest.mark.parametrize(("edit", "rule"), [
    (lambda d: d.update(measurement={"delay_steps": 10}, plant={"model": "double-integrator"}), "latency"),
    (lambda d: d.update(plant={"parameters": {"mass": -0.03}}), "mass"),
    (lambda d: d.update(wind={"mean": [1e308, 0.0, 0.0]}), "wind"),
    (lambda d: d.update(communication={"link": {}}), "link"),
    (lambda d: d["simulation"].update(duration=1e-12), "duration"),
    (lambda d: d.update(world={"ground_height": 0.45}), "ground"),
])
def test_the_rules_checker_sees_what_the_validator_refuses(edit: Any, rule: str) -> None:
    """Each rule of :func:`broken_rules` (or check's verdict) catches a case the issue found
    accepted: the property above can fail."""
    data = copy.deepcopy(BASES["exp1.toml"])
    edit(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(to_toml(data))
        assert _cli(["validate", str(path)])[0] > 0
        assert broken_rules(data) or _cli(["check", str(path)])[0] == 1, rule


@pytest.mark.parametrize("model", ["quadcopter", "crazyflie", "double-integrator"])
def test_the_imu_kalman_rule_is_the_plants_outputs(model: str) -> None:
    """The rule "imu-kalman without IMU outputs" flags exactly the built-in plants whose FMU has
    no imu.acc.* output (read from the plant catalogue), as validate refuses them."""
    from niswarm.models import PlantKind, plant_spec

    has_imu = {"imu.acc.x", "imu.gyro.x"} <= set(plant_spec(PlantKind(model)).output_names)
    data = copy.deepcopy(BASES["exp1.toml"])
    data.update(plant={"model": model}, estimator={"kind": "imu-kalman", "fix_std": 0.01})
    flagged = "imu-kalman without IMU outputs" in broken_rules(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(to_toml(data))
        code, out, err = _cli(["validate", str(path)])
    assert flagged is not has_imu
    assert ("'imu-kalman' needs plants with IMU outputs" in out + err) is flagged, out + err
