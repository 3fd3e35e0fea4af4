"""The compiled ``crazyflie`` FMU against RotorPy 3.0's Multirotor fed the same motor commands
(issue 20 item 5(c)).

Our FMU flies a step manoeuvre with its own firmware (``controller_pid`` behind the base
station's setpoint) stepped every 1 ms; after every tick we read its four PWM commands and
its rotor speeds (from its thrust outputs, on its rotor curve).  RotorPy's
``rotorpy.vehicles.multirotor.Multirotor`` (its own rigid body, rotor geometry, rotor-speed
lag ω' = (ω_c − ω)/τ_m, thrust k_eta ω², yaw torque k_m ω², integrated by scipy RK45 at
rtol 1e-10) is then fed those commands open loop (``control_abstraction=
'cmd_motor_thrusts'``): the thrust each PWM holds by the plant's own chain (8-bit duty ×
battery voltage → the firmware's cubic thrust fit; ``pwm_duty``,
``motor_thrust_from_voltage``), which RotorPy turns into the rotor speed √(T / k_eta) it
drives to, held over the tick.  A second variant closes the loop: our firmware (the plant's
own discrete update) flies RotorPy's vehicle, reading its state after every tick.  Open
loop nothing corrects RotorPy's flight, so every difference of the two plants accumulates:
a strict check of the FMU's vehicle half.

RotorPy's rotor law is linear in ω and its thrust a pure ω²; drone-models' (our default) is
``ω' = k1 (ω_c − ω) + k2 (ω_c² − ω²)`` with separate speed-up and slow-down coefficients and
``T = c1 ω + c2 ω²``.  So the comparison is made with our plant set to what RotorPy can
represent (:func:`linear_rotors`: k2 = 0, c1 = 0, one τ for both directions, the hover
linearisation of drone-models' law), RotorPy given our vehicle (:func:`rotorpy_params`:
mass, Förster's inertia tensor with its products, arm, k_eta = c2 (30/π)², k_m =
thrust2torque · k_eta, no speed limits), both without drag or with RotorPy's rotor drag
matched to ours at hover (k_d = drag_xy m / (4 ω_h), k_z likewise; RotorPy scales it with
Σ ω_i and adds hub-velocity terms); and once with our default drone-models law against
RotorPy's linear lag, which shows what RotorPy's motor model leaves out.

Run: ``python benchmarks/crazyflie_rotorpy.py`` (about a minute; ``--quick``: one case).
"""

from __future__ import annotations

import argparse
import copy
import functools
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from numpy.typing import NDArray
from rotorpy.vehicles.crazyflie_params import quad_params as ROTORPY_CRAZYFLIE
from rotorpy.vehicles.multirotor import Multirotor

from niswarm.fmus import build_fmu, plant_request
from niswarm.models import (
    CrazyflieParams,
    PlantKind,
    SetpointInterface,
    crazyflie_model,
    motor_thrust_from_voltage,
    pwm_duty,
    rotor_speed_for_thrust,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _rotor_layout import rotor_order  # noqa: E402 - the benchmarks folder is no package

TICK = 1e-3  # s: the firmware's loop and the FMU's step here
RPM = math.pi / 30.0  # rad/s per rpm
_RK45 = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12}
_OUTPUTS = ("pos.x", "pos.y", "pos.z", "q.w", "q.x", "q.y", "q.z", "pwm.1", "pwm.2", "pwm.3", "pwm.4",
            "thrust.1", "thrust.2", "thrust.3", "thrust.4")

# the inputs (a_cmd.x, a_cmd.y, a_cmd.z, yaw_cmd) at time t [s]
Inputs = Callable[[float], tuple[float, float, float, float]]


def hover_rotor_speed(params: CrazyflieParams) -> float:
    """Rotor speed [rpm] of hover (m g / 4 per rotor on the rotor curve)."""
    c1, c2 = params.rpm2thrust_1, params.rpm2thrust_2
    t = params.mass * params.gravity / 4.0
    return (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * t)) / (2.0 * c2)


def hover_rotor_rate(params: CrazyflieParams) -> float:
    """The rotor law's rate at hover [1/s], the mean of speed-up and slow-down:
    ∂ω'/∂ω_c = k1 + 2 k2 ω_h each (the linearisation's slope from both sides)."""
    w = hover_rotor_speed(params)
    up = params.rotor_up_1 + 2.0 * params.rotor_up_2 * w
    down = params.rotor_down_1 + 2.0 * params.rotor_down_2 * w
    return 0.5 * (up + down)


def linear_rotors(params: CrazyflieParams, *, drag: bool) -> CrazyflieParams:
    """``params`` with RotorPy's motor model: ω' = (ω_c − ω)/τ (τ the hover rate of
    drone-models' law, both directions), T = c2 ω²; drag 0 unless ``drag``."""
    rate = hover_rotor_rate(params)
    out = params.with_overrides(rotor_up_1=rate, rotor_up_2=0.0, rotor_down_1=rate, rotor_down_2=0.0,
                                rpm2thrust_1=0.0)
    return out if drag else out.with_overrides(drag_xy=0.0, drag_z=0.0)


def rotorpy_params(params: CrazyflieParams, tau: float, *, drag: bool) -> dict:
    """RotorPy's quad_params for our vehicle: mass, inertia (with products), our arm on the
    diagonals, k_eta the hover secant of our rotor curve (T_h / ω_h²: c2 (30/π)² when
    c1 = 0), k_m = thrust2torque k_eta, tau_m = ``tau``, no speed limits, no parasitic drag;
    rotor drag k_d, k_z matched to our linear drag at hover (``drag``) or 0."""
    qp = copy.deepcopy(ROTORPY_CRAZYFLIE)
    (ixx, iyy, izz), (ixy, ixz, iyz) = params.inertia, params.inertia_products
    w_h = hover_rotor_speed(params)
    k_eta = (params.rpm2thrust_1 * w_h + params.rpm2thrust_2 * w_h * w_h) / (w_h * RPM) ** 2
    w4 = 4.0 * hover_rotor_speed(params) * RPM
    qp.update(mass=params.mass, Ixx=ixx, Iyy=iyy, Izz=izz, Ixy=ixy, Ixz=ixz, Iyz=iyz, k_eta=k_eta,
              k_m=params.thrust2torque * k_eta, tau_m=tau, rotor_speed_min=0.0, rotor_speed_max=1e6,
              motor_noise_std=0.0, c_Dx=0.0, c_Dy=0.0, c_Dz=0.0, k_h=0.0, k_flap=0.0,
              k_d=params.drag_xy * params.mass / w4 if drag else 0.0,
              k_z=params.drag_z * params.mass / w4 if drag else 0.0)
    qp["rotor_pos"] = {k: v / np.linalg.norm(v) * params.arm for k, v in ROTORPY_CRAZYFLIE["rotor_pos"].items()}
    return qp


def thrust_commands(params: CrazyflieParams) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The steady thrust [N] each PWM (4,) holds: 8-bit duty × battery voltage → the
    firmware's cubic fit (the plant's chain; our rotor then drives to the speed of that
    thrust on its curve, RotorPy's to sqrt(T / k_eta): the same speed when c1 = 0)."""
    pwm = ca.SX.sym("pwm", 4)
    volts = pwm_duty(pwm, params.motor_pwm_bits) * params.battery_voltage
    thrust = ca.fmax(motor_thrust_from_voltage(ca.DM(params.vmotor2thrust), volts), 0.0)
    fn = ca.Function("thrust_cmd", [pwm], [thrust])
    return lambda p: np.array(fn(p)).ravel()


@dataclass(frozen=True, slots=True)
class Flight:
    """Samples every tick: position (n, 3) [m], quaternion wxyz (n, 4), PWM (n, 4) (the
    command held over the next tick), rotor speeds (n, 4) [rpm]."""

    pos: NDArray[np.float64]
    quat: NDArray[np.float64]
    pwm: NDArray[np.float64]
    rotor: NDArray[np.float64]


class FmuRunner:
    """Our compiled crazyflie FMU (built once), stepped one tick at a time."""

    def __init__(self, workdir: Path) -> None:
        self.path = build_fmu(plant_request(PlantKind.CRAZYFLIE).model, workdir, integration_step=TICK).path
        self.md = read_model_description(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzip = extract(str(self.path), unzipdir=str(workdir / "unzip"))

    def fly(self, params: CrazyflieParams, inputs: Inputs, duration: float) -> Flight:
        """The FMU's flight: inputs set every 10 ms (a 100 Hz base station), one doStep per tick."""
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="cf")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        names = [r[0] for r in _table(params)]
        fmu.setReal([self.vr[n] for n in names], [v for _, v in _table(params)])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        out_vr = [self.vr[n] for n in _OUTPUTS]
        in_vr = [self.vr[n] for n in ("a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd")]
        n = round(duration / TICK)
        rows = [fmu.getReal(out_vr)]
        for k in range(n):
            if k % 10 == 0:
                fmu.setReal(in_vr, list(inputs(k * TICK)))
            fmu.doStep(k * TICK, TICK)
            rows.append(fmu.getReal(out_vr))
        fmu.terminate()
        fmu.freeInstance()
        a = np.array(rows)
        # the rotor speeds from the thrust outputs (the rotor curve's larger root)
        rotor = np.array(rotor_speed_for_thrust(ca.DM(a[:, 11:15]), params.rpm2thrust_1, params.rpm2thrust_2))
        return Flight(a[:, 0:3], a[:, 3:7], a[:, 7:11], rotor)


@functools.cache
def _parameter_names() -> tuple[str, ...]:
    return tuple(v.name for v in crazyflie_model().parameters)


def _table(params: CrazyflieParams) -> list[tuple[str, float]]:
    """Every FMU parameter of ``params`` by name."""
    return list(zip(_parameter_names(), params.values()))


def _vehicle(qp: dict, ours: Flight, aero: bool) -> tuple[Multirotor, dict]:
    q0 = ours.quat[0]
    inverse = np.argsort(rotor_order(qp))  # RotorPy rotor k is our motor inverse[k]
    state = {"x": ours.pos[0].copy(), "v": np.zeros(3), "q": np.array([q0[1], q0[2], q0[3], q0[0]]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": (ours.rotor[0] * RPM)[inverse]}
    return Multirotor(qp, initial_state=state, control_abstraction="cmd_motor_thrusts", aero=aero,
                      enable_ground=False, integrator_kwargs=_RK45), state


def replay_on_rotorpy(params: CrazyflieParams, qp: dict, ours: Flight, *, aero: bool) -> Flight:
    """RotorPy's Multirotor from our initial state, fed ``ours``' PWM (as the thrusts they
    hold, :func:`thrust_commands`) one tick at a time, open loop."""
    order = rotor_order(qp)
    inverse = np.argsort(order)
    command = thrust_commands(params)
    vehicle, state = _vehicle(qp, ours, aero)
    n = len(ours.pos)
    pos, quat, rotor = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 4))
    for k in range(n):
        q = state["q"]
        pos[k], quat[k] = state["x"], (q[3], q[0], q[1], q[2])
        rotor[k] = state["rotor_speeds"][list(order)] / RPM
        if k == n - 1:
            break
        state = vehicle.step(state, {"cmd_motor_thrusts": command(ours.pwm[k])[inverse]}, TICK)
    return Flight(pos, quat, ours.pwm, rotor)


def firmware_on_rotorpy(params: CrazyflieParams, qp: dict, ours: Flight, inputs: Inputs, *,
                        aero: bool) -> Flight:
    """RotorPy's Multirotor flown by our firmware (closed loop): after each RotorPy tick its
    state is mapped into ours (quaternion xyzw → wxyz, rotor speeds to rpm, our numbering)
    and the plant's own discrete update (``ContinuousModel.update``: sensors, the base
    station's setpoint, ``controller_pid``, mixer, PWM) gives the next PWM, as in the FMU."""
    order = rotor_order(qp)
    inverse = np.argsort(order)
    command = thrust_commands(params)
    model = crazyflie_model(params)
    p = np.array(params.values())
    x = np.array(model.init(p)).ravel()
    pwm0 = [v.name for v in model.states].index("pwm.1")
    u = np.zeros(len(model.inputs))
    u[[v.name for v in model.inputs].index("setpoint_count")] = -1.0
    vehicle, state = _vehicle(qp, ours, aero)
    n = len(ours.pos)
    pos, quat, rotor, pwm = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 4))
    for k in range(n):
        q = state["q"]
        pos[k], quat[k] = state["x"], (q[3], q[0], q[1], q[2])
        rotor[k] = state["rotor_speeds"][list(order)] / RPM
        if k > 0:
            x[0:17] = np.concatenate([pos[k], state["v"], quat[k], state["w"], rotor[k]])
            x = np.array(model.update(x, u, p, TICK)).ravel()
        pwm[k] = x[pwm0:pwm0 + 4]
        if k == n - 1:
            break
        if k % 10 == 0:
            u[0:4] = inputs(k * TICK)
        state = vehicle.step(state, {"cmd_motor_thrusts": command(pwm[k])[inverse]}, TICK)
    return Flight(pos, quat, pwm, rotor)


def attitude_angle(qa: NDArray[np.float64], qb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle (n,) [rad] between attitudes qa, qb (n, 4) wxyz."""
    w = np.abs(np.sum(qa * qb, axis=1))
    v = qa[:, :1] * qb[:, 1:] - qb[:, :1] * qa[:, 1:] - np.cross(qa[:, 1:], qb[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), w)


def tilt(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle (n,) [rad] between the body z axis and world +Z."""
    return np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0))


def step_inputs(axis: int, size: float, length: float = 1.0) -> Inputs:
    """``size`` on input ``axis`` (0..2 a_cmd [m/s2], 3 yaw_cmd [rad]) for t < ``length``
    [s] (the yaw command held after it), then 0."""
    def inputs(t: float) -> tuple[float, float, float, float]:
        u = [0.0, 0.0, 0.0, 0.0]
        if t < length - 1e-12 or axis == 3:
            u[axis] = size
        return (u[0], u[1], u[2], u[3])
    return inputs


@dataclass(frozen=True, slots=True)
class Case:
    """A manoeuvre: name, duration [s], inputs, setpoint interface."""

    name: str
    duration: float
    inputs: Inputs
    interface: SetpointInterface = SetpointInterface.ATTITUDE


def cases() -> tuple[Case, ...]:
    """The step manoeuvres of the table."""
    return (
        Case("hover (trim), 1 s", 1.0, step_inputs(0, 0.0)),
        Case("a_cmd.x = 1 m/s2 for 1 s, then 0 (3 s)", 3.0, step_inputs(0, 1.0)),
        Case("a_cmd.z = 1 m/s2 for 1 s, then 0 (3 s)", 3.0, step_inputs(2, 1.0)),
        Case("yaw_cmd = 0.5 rad step (2 s)", 2.0, step_inputs(3, 0.5)),
        Case("velocity interface: a_cmd.x = 1 m/s2 for 1 s (3 s)", 3.0, step_inputs(0, 1.0),
             SetpointInterface.VELOCITY),
    )


@dataclass(frozen=True, slots=True)
class Comparison:
    """Max differences over a case between our FMU and RotorPy fed its commands."""

    case: str
    pair: str
    max_pos_m: float
    max_att_rad: float
    max_rotor_rel: float  # max |Δω| / ω_hover
    max_tilt_deg: float
    travel_m: float  # ‖p(end) − p0‖ of our flight

    def row(self) -> str:
        return (f"| {self.case} | {self.pair} | {self.max_pos_m * 1e3:.3g} mm | {self.max_att_rad:.2e} | "
                f"{self.max_rotor_rel:.2e} | {self.max_tilt_deg:.1f} | {self.travel_m:.3f} |")


def compare(case: str, pair: str, ours: Flight, theirs: Flight, hover_rpm: float) -> Comparison:
    """The max differences of position, attitude and rotor speed."""
    return Comparison(case, pair, float(np.max(np.linalg.norm(ours.pos - theirs.pos, axis=1))),
                      float(np.max(attitude_angle(ours.quat, theirs.quat))),
                      float(np.max(np.abs(ours.rotor - theirs.rotor)) / hover_rpm),
                      math.degrees(float(np.max(tilt(ours.quat)))),
                      float(np.linalg.norm(ours.pos[-1] - ours.pos[0])))


PAIRS = ("linear rotors, no drag", "linear rotors, drag", "linear rotors, drag, our firmware flying RotorPy",
         "drone-models rotors vs RotorPy's lag, no drag",
         "drone-models rotors vs RotorPy's lag, no drag, our firmware flying RotorPy")


def run_case(runner: FmuRunner, case: Case, pairs: tuple[str, ...] = PAIRS) -> list[Comparison]:
    """Our FMU against RotorPy for ``case``, per pair (see the module docstring)."""
    base = CrazyflieParams(init_pos=(0.0, 0.0, 1.0), setpoint_interface=float(case.interface),
                           imu_acc_noise_density=0.0, imu_gyro_noise_density=0.0)
    out = []
    for pair in pairs:
        drag = "no drag" not in pair
        ours_p = linear_rotors(base, drag=drag) if pair.startswith("linear") else \
            base.with_overrides(drag_xy=0.0, drag_z=0.0)
        tau = 1.0 / hover_rotor_rate(base)
        qp = rotorpy_params(ours_p, tau, drag=drag)
        ours = runner.fly(ours_p, case.inputs, case.duration)
        if "firmware" in pair:
            theirs = firmware_on_rotorpy(ours_p, qp, ours, case.inputs, aero=drag)
        else:
            theirs = replay_on_rotorpy(ours_p, qp, ours, aero=drag)
        out.append(compare(case.name, pair, ours, theirs, hover_rotor_speed(ours_p)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="only the x step, linear rotors without drag")
    args = parser.parse_args()
    p = CrazyflieParams()
    tau = 1.0 / hover_rotor_rate(p)
    print(f"crazyflie defaults (cf2x_L250): mass {p.mass} kg, arm {p.arm} m, hover rotor speed "
          f"{hover_rotor_speed(p):.1f} rpm; drone-models' rotor law at hover: speed-up "
          f"{1 / (p.rotor_up_1 + 2 * p.rotor_up_2 * hover_rotor_speed(p)):.4f} s, slow-down "
          f"{1 / (p.rotor_down_1 + 2 * p.rotor_down_2 * hover_rotor_speed(p)):.4f} s -> RotorPy tau_m {tau:.4f} s; "
          f"k_eta {linear_rotors(p, drag=False).rpm2thrust_2 / RPM ** 2:.4e} N/(rad/s)^2")
    print(f"RotorPy integrator {_RK45}, fed the FMU's PWM every {TICK * 1e3:g} ms\n")
    print("| case | our plant / RotorPy's | max ‖Δp‖ | max Δattitude rad | max |Δω|/ω_h | max tilt ° "
          "| ‖p(end) − p0‖ m |")
    print("|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        runner = FmuRunner(Path(tmp))
        todo = cases()[1:2] if args.quick else cases()
        for case in todo:
            for c in run_case(runner, case, PAIRS[:1] if args.quick else PAIRS):
                print(c.row(), flush=True)
    print(f"\nwall time {time.perf_counter() - t0:.1f} s (machine shared and loaded)")


if __name__ == "__main__":
    main()
