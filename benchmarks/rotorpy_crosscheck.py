"""Cross-check of niswarm's quadcopter (plant + inner loop) against RotorPy 3.0.

Our inner loop (the controller part of the CasADi model) flies RotorPy's Crazyflie
plant (``rotorpy.vehicles.multirotor.Multirotor`` with ``crazyflie_params``: its mass,
inertia, arm, rotor-speed motor lag, rotor drag), stepped by RotorPy's own integrator
(``Multirotor.step``, scipy RK45 at tight tolerances) every ``h`` = 1 ms with the motor
thrust command held over the step (``control_abstraction='cmd_motor_thrusts'``).  The
reference is our CasADi model (the function the FMU is generated from) with its
parameters set to RotorPy's values (:func:`matched_params`), integrated as the FMU does
(RK4 at 1 ms, quaternion renormalised after each step), once with the controller
continuous (as in the FMU) and once sampled and held like the RotorPy run.

**The controller is not re-implemented.** The model's ODE is
``T' = (T_cmd(x, u) - T) / motor_tau`` on the motor thrusts, so the inner loop's command
is read off the public ODE function exactly: ``T_cmd = T + motor_tau · T'``, evaluated
at RotorPy's state mapped into ours (quaternion xyzw -> wxyz, motor thrusts
``k_eta · rotor_speed²``, RotorPy's rotors reordered to the Crazyflie numbering).

Run: ``python benchmarks/rotorpy_crosscheck.py`` (about a minute on a loaded 2-core
machine); prints the parameter mapping and the comparison table.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rotorpy.vehicles.crazyflie_params import quad_params as ROTORPY_CRAZYFLIE
from rotorpy.vehicles.multirotor import Multirotor
from scipy.spatial.transform import Rotation

from niswarm.models import QuadcopterParams, design_inner_loop_gains, quadcopter_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _rotor_layout import rotor_order  # noqa: E402 - the benchmarks folder is no package

H = 1e-3  # s, inner-loop step (the FMU's RK4 integration step)
_NX_BODY = 17  # pos, vel, q (wxyz), omega, motor thrusts; the model's IMU states follow
# RotorPy's integrator tolerances: far below the differences measured (1e-5 m and up).
_RK45 = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12}

# a_cmd [m/s2] from the step's start time [s] and the vehicle's position there (3,) [m]
Command = Callable[[float, NDArray[np.float64]], tuple[float, float, float]]


def hover_rotor_speed(qp: dict) -> float:
    """Rotor speed [rad/s] of RotorPy's vehicle at hover, sqrt(m g / (4 k_eta))."""
    return math.sqrt(qp["mass"] * 9.81 / (4.0 * qp["k_eta"]))


def matched_params(qp: dict, *, drag: bool = True) -> QuadcopterParams:
    """Our parameters with every plant value RotorPy has replaced by RotorPy's.

    mass, inertia (diagonal, products 0), arm (RotorPy's rotors at ``d`` on the
    diagonals), torque_coeff = k_m / k_eta, motor_tau = tau_m, motor_thrust_max =
    k_eta · rotor_speed_max², collective limits 10 % / 90 % of 4 · motor_thrust_max (our
    rule), linear drag k_d, k_z times the four hover rotor speeds over the mass (our
    rule, at RotorPy's mass), inner-loop gains re-designed for tau_m (our rule).
    """
    arm = float(np.linalg.norm(qp["rotor_pos"]["r1"]))
    t_max = qp["k_eta"] * qp["rotor_speed_max"] ** 2
    w4 = 4.0 * hover_rotor_speed(qp)
    return QuadcopterParams().with_overrides(
        mass=qp["mass"], inertia=(qp["Ixx"], qp["Iyy"], qp["Izz"]),
        inertia_products=(qp["Ixy"], qp["Ixz"], qp["Iyz"]), arm=arm,
        torque_coeff=qp["k_m"] / qp["k_eta"], motor_tau=qp["tau_m"],
        motor_thrust_min=qp["k_eta"] * qp["rotor_speed_min"] ** 2, motor_thrust_max=t_max,
        collective_thrust_min=0.1 * 4.0 * t_max, collective_thrust_max=0.9 * 4.0 * t_max,
        drag_xy=qp["k_d"] * w4 / qp["mass"] if drag else 0.0,
        drag_z=qp["k_z"] * w4 / qp["mass"] if drag else 0.0,
        **design_inner_loop_gains(qp["tau_m"]).as_overrides())


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Samples every ``H``: time (n,), position (n, 3) [m], quaternion wxyz (n, 4).

    For a RotorPy run also what differs, to first order, from our plant driven by the
    same motor commands: ``force_excess`` (n, 3) [N, world] and ``damping`` (n, 3, 3)
    [1/s] (:meth:`predicted_offset`).
    """

    t: NDArray[np.float64]
    pos: NDArray[np.float64]
    quat: NDArray[np.float64]
    force_excess: NDArray[np.float64] | None = None
    damping: NDArray[np.float64] | None = None

    def predicted_offset(self, mass: float) -> NDArray[np.float64]:
        """(n, 3) [m]: the position offset of this RotorPy run from our plant predicted
        from ``force_excess`` alone, ``m Δp'' = force_excess − m R D Rᵀ Δp'`` from rest
        (trapezoidal force, explicit damping)."""
        if self.force_excess is None or self.damping is None:
            raise ValueError("only a RotorPy run has a force excess")
        h = self.t[1] - self.t[0]
        acc = self.force_excess / mass
        vel, off = np.zeros(3), np.zeros((len(self.t), 3))
        for k in range(len(self.t) - 1):
            v_next = vel + h * (0.5 * (acc[k] + acc[k + 1]) - self.damping[k] @ vel)
            off[k + 1] = off[k] + 0.5 * h * (vel + v_next)
            vel = v_next
        return off


def _excess(qp: dict, aero: bool, drag: NDArray[np.float64], rot: NDArray[np.float64],
            vel: NDArray[np.float64], speeds: NDArray[np.float64], thrust_lag: NDArray[np.float64]
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """RotorPy's force minus ours (world, [N]) at one sample, and our drag R D Rᵀ.

    Thrust: RotorPy's k_eta Σ ω_i² minus our lagged thrusts for the same commands (the
    rotor-speed lag's loss, k [(lag δω_c)² − lag(δω_c²)] ≤ 0 per rotor by Jensen), along
    b3.  Drag (aero): RotorPy's rotor drag scales with Σ ω_i, ours with 4 ω_hover:
    −R K (Σ ω_i − 4 ω_hover) Rᵀ v (its hub-velocity terms ω × r_i cancel in the sum at
    equal rotor speeds and are left out).
    """
    thrust_gap = qp["k_eta"] * np.sum(speeds ** 2) - np.sum(thrust_lag)
    force = rot[:, 2] * thrust_gap
    if aero:
        k = np.array([qp["k_d"], qp["k_d"], qp["k_z"]])
        excess = np.sum(speeds) - 4.0 * hover_rotor_speed(qp)
        force = force - rot @ (k * excess * (rot.T @ vel))
    return force, rot @ np.diag(drag) @ rot.T


class OurModel:
    """Our CasADi quadcopter model with numeric parameters; RK4 as in the FMU."""

    def __init__(self, params: QuadcopterParams) -> None:
        model = quadcopter_model(params)
        self.p = np.array(params.values())
        self.tau = params.motor_tau
        self.drag_xy, self.drag_z = params.drag_xy, params.drag_z
        self._ode, self._project = model.ode, model.project
        self.nx = len(model.states)
        self.x_hover = np.array(model.init(self.p)).ravel()

    def f(self, x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """x' (nx,) of the plant + continuous inner loop."""
        return np.array(self._ode(x, u, self.p)).ravel()

    def thrust_cmd(self, x17: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The inner loop's motor thrust commands (4,) [N] at body state x17 (17,)."""
        x = np.zeros(self.nx)
        x[:_NX_BODY] = x17
        return x17[13:17] + self.tau * self.f(x, u)[13:17]

    def project(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array(self._project(x)).ravel()


def _inputs(a_cmd: tuple[float, float, float]) -> NDArray[np.float64]:
    return np.array([*a_cmd, 0.0, 0.0, 0.0, 0.0, 0.0])  # a_cmd, yaw_cmd 0, still air, motors running


def simulate_ours(model: OurModel, x0: NDArray[np.float64], command: Command, steps: int, *,
                  sampled: bool, h: float = H) -> Trajectory:
    """RK4 of our model from body state x0 (17,); ``sampled``: the thrust command is
    evaluated at the start of each step and held (as on RotorPy), else continuous."""
    x = np.zeros(model.nx)
    x[:_NX_BODY] = x0
    out = np.empty((steps + 1, _NX_BODY))
    out[0] = x[:_NX_BODY]
    for k in range(steps):
        u = _inputs(command(k * h, x[0:3]))
        if sampled:
            t_cmd = model.thrust_cmd(x[:_NX_BODY], u)

            def f(z: NDArray[np.float64], t_cmd: NDArray[np.float64] = t_cmd,
                  u: NDArray[np.float64] = u) -> NDArray[np.float64]:
                dz = model.f(z, u)
                dz[13:17] = (t_cmd - z[13:17]) / model.tau
                return dz
        else:
            def f(z: NDArray[np.float64], u: NDArray[np.float64] = u) -> NDArray[np.float64]:
                return model.f(z, u)
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = model.project(x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
        out[k + 1] = x[:_NX_BODY]
    return Trajectory(np.arange(steps + 1) * h, out[:, 0:3], out[:, 6:10])


def simulate_rotorpy(model: OurModel, qp: dict, x0: NDArray[np.float64], command: Command,
                     steps: int, *, aero: bool, h: float = H) -> Trajectory:
    """RotorPy's Multirotor flown by our inner loop, the thrust command held over h."""
    order = rotor_order(qp)
    inverse = np.argsort(order)  # RotorPy rotor k is our motor inverse[k]
    speeds0 = np.sqrt(x0[13:17] / qp["k_eta"])
    state = {"x": x0[0:3].copy(), "v": x0[3:6].copy(),
             "q": np.array([x0[7], x0[8], x0[9], x0[6]]), "w": x0[10:13].copy(),
             "wind": np.zeros(3), "rotor_speeds": speeds0[inverse]}
    vehicle = Multirotor(copy.deepcopy(qp), initial_state=state, control_abstraction="cmd_motor_thrusts",
                         aero=aero, enable_ground=False, integrator_kwargs=_RK45)
    pos, quat = np.empty((steps + 1, 3)), np.empty((steps + 1, 4))
    force, damping = np.empty((steps + 1, 3)), np.empty((steps + 1, 3, 3))
    drag = np.array([model.drag_xy, model.drag_xy, model.drag_z])
    thrust_lag = x0[13:17].copy()  # our motor model (exact ZOH step of the thrust lag)
    decay = math.exp(-h / qp["tau_m"])
    t_min, t_max = (qp["k_eta"] * qp[k] ** 2 for k in ("rotor_speed_min", "rotor_speed_max"))
    for k in range(steps + 1):
        q = state["q"]
        pos[k], quat[k] = state["x"], (q[3], q[0], q[1], q[2])
        speeds = state["rotor_speeds"][list(order)]
        force[k], damping[k] = _excess(qp, aero, drag, Rotation.from_quat(q).as_matrix(),
                                       state["v"], speeds, thrust_lag)
        if k == steps:
            break
        x17 = np.concatenate([state["x"], state["v"], quat[k], state["w"],
                              qp["k_eta"] * speeds ** 2])
        t_cmd = model.thrust_cmd(x17, _inputs(command(k * h, state["x"])))
        state = vehicle.step(state, {"cmd_motor_thrusts": t_cmd[inverse]}, h)
        held = np.clip(t_cmd, t_min, t_max)
        thrust_lag = held + (thrust_lag - held) * decay
    return Trajectory(np.arange(steps + 1) * h, pos, quat, force, damping)


def attitude_angle(qa: NDArray[np.float64], qb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle (n,) [rad] between attitudes qa, qb (n, 4) wxyz."""
    w = np.abs(np.sum(qa * qb, axis=1))
    # the vector part of qa* ⊗ qb, accurate for small angles (arccos of w is not)
    v = (qa[:, :1] * qb[:, 1:] - qb[:, :1] * qa[:, 1:] - np.cross(qa[:, 1:], qb[:, 1:]))
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), w)


def tilt(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle (n,) [rad] between the body z axis and world +Z, from wxyz quaternions."""
    return np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0))


@dataclass(frozen=True, slots=True)
class Case:
    """One manoeuvre: duration [s], a factory of its a_cmd law (fresh state per run) and
    the initial body rate."""

    name: str
    duration: float
    command: Callable[[], Command]
    omega0: tuple[float, float, float] = (0.0, 0.0, 0.0)  # initial body rate [rad/s]
    # False: the command feeds back the position, so the open-loop force-excess
    # prediction of the gap does not apply (no residual column)
    open_loop: bool = True


def step_command(axis: int, size: float = 1.0, length: float = 1.0) -> Callable[[], Command]:
    """a_cmd(t) [m/s2]: ``size`` on world axis ``axis`` for t < ``length`` [s], then 0."""
    def command(t: float, pos: NDArray[np.float64]) -> tuple[float, float, float]:
        a = [0.0, 0.0, 0.0]
        if t < length - 1e-12:
            a[axis] = size
        return (a[0], a[1], a[2])
    return lambda: command


class NIOuterLoop:
    """The paper's outer loop for one agent pinned to a static target (weight 1):
    ``u = σ N(s) ξ``, ``ξ = p − r``, N(s) = −(s + 1)/(s + 10) = −1 + 9/(s + 10), σ = 20,
    sampled every ``h_comm`` = 10 ms with ξ and u held (exact ZOH discretisation of
    N's state x' = −10 x + ξ; this re-implements the controller FMU's N(s), which the
    cross-check only needs as a common outer law for both plants)."""

    def __init__(self, target: tuple[float, float, float], *, sigma: float = 20.0,
                 h_comm: float = 0.01, h: float = H) -> None:
        self.target, self.sigma = np.array(target), sigma
        self.every = round(h_comm / h)
        self.h = h
        self.a_d, self.b_d = math.exp(-10.0 * h_comm), (1.0 - math.exp(-10.0 * h_comm)) / 10.0
        self.x = np.zeros(3)
        self.u = np.zeros(3)

    def __call__(self, t: float, pos: NDArray[np.float64]) -> tuple[float, float, float]:
        if round(t / self.h) % self.every == 0:
            xi = pos - self.target
            self.u = self.sigma * (9.0 * self.x - xi)
            self.x = self.a_d * self.x + self.b_d * xi
        return (float(self.u[0]), float(self.u[1]), float(self.u[2]))


TARGET = (0.3, -0.2, 0.2)  # m, the outer-loop case's static target (from the origin)


def cases() -> tuple[Case, ...]:
    """The manoeuvres of the table (hover, hover recovery, steps in x and z, outer loop)."""
    zero = step_command(0, size=0.0)
    return (
        Case("hover (trim)", 1.0, zero),
        Case("hover, recover from omega0 = (2, -1, 0.5) rad/s", 2.0, zero, (2.0, -1.0, 0.5)),
        Case("a_cmd.x = 1 m/s2 for 1 s, then 0", 3.0, step_command(0)),
        Case("a_cmd.z = 1 m/s2 for 1 s, then 0", 3.0, step_command(2)),
        Case(f"NI outer loop (sigma 20, 100 Hz) to the target {TARGET} m", 5.0,
             lambda: NIOuterLoop(TARGET), open_loop=False),
    )


@dataclass(frozen=True, slots=True)
class Comparison:
    """Differences between two trajectories over a case (max over time)."""

    case: str
    pair: str
    max_pos_m: float  # max ‖Δp‖ [m]
    max_att_rad: float  # max attitude angle between the two [rad]
    max_tilt_rad: float  # max tilt of the first trajectory [rad]
    final_pos_m: float  # ‖p‖ of the first trajectory at the end [m] (scale)
    # max ‖Δp − offset‖ [m]: what the rotor-speed lag's thrust deficit does not
    # explain (predicted_offset; NaN unless the first run is RotorPy's)
    residual_m: float = math.nan

    def row(self) -> str:
        res = "—" if math.isnan(self.residual_m) else f"{self.residual_m:.3e}"
        return (f"| {self.case} | {self.pair} | {self.max_pos_m:.3e} | {res} | "
                f"{self.max_att_rad:.3e} | {math.degrees(self.max_tilt_rad):.2f} | "
                f"{self.final_pos_m:.4f} |")


def compare(case: str, pair: str, a: Trajectory, b: Trajectory, x0: NDArray[np.float64], *,
            mass: float = ROTORPY_CRAZYFLIE["mass"], predict: bool = True) -> Comparison:
    """max ‖Δp‖, max attitude angle, a's max tilt and final displacement; if ``a`` is a
    RotorPy run, the largest difference its thrust deficit does not explain."""
    diff = a.pos - b.pos
    residual = math.nan
    if predict and a.force_excess is not None:
        diff_res = diff - a.predicted_offset(mass)
        residual = float(np.max(np.linalg.norm(diff_res, axis=1)))
    return Comparison(case, pair, float(np.max(np.linalg.norm(diff, axis=1))),
                      float(np.max(attitude_angle(a.quat, b.quat))), float(np.max(tilt(a.quat))),
                      float(np.linalg.norm(a.pos[-1] - x0[0:3])), residual)


def run_case(case: Case, *, qp: dict = ROTORPY_CRAZYFLIE,
             pairs: Sequence[str] = ("rotorpy-ours", "rotorpy-ours_cont", "ours-ours_cont",
                                     "nodrag"),
             h: float = H) -> list[Comparison]:
    """The comparisons of one case.

    Pairs: ``rotorpy-ours`` RotorPy (aero on) vs our model, both with the inner loop
    sampled every h; ``rotorpy-ours_cont`` RotorPy vs our model with the continuous inner
    loop (the FMU); ``ours-ours_cont`` the sampling effect alone; ``nodrag`` RotorPy with
    ``aero=False`` vs our model with drag 0 (both sampled): the motor model (rotor speed
    vs thrust lag) is the only difference left.
    """
    steps = round(case.duration / h)
    out: list[Comparison] = []
    runs: dict[str, Trajectory] = {}
    model = OurModel(matched_params(qp))
    x0 = model.x_hover[:_NX_BODY].copy()
    x0[10:13] = case.omega0

    def get(name: str) -> Trajectory:
        if name not in runs:
            if name == "rotorpy":
                runs[name] = simulate_rotorpy(model, qp, x0, case.command(), steps, aero=True, h=h)
            elif name == "ours":
                runs[name] = simulate_ours(model, x0, case.command(), steps, sampled=True, h=h)
            elif name == "ours_cont":
                runs[name] = simulate_ours(model, x0, case.command(), steps, sampled=False, h=h)
        return runs[name]

    for pair in pairs:
        if pair == "nodrag":
            bare = OurModel(matched_params(qp, drag=False))
            a = simulate_rotorpy(bare, qp, x0, case.command(), steps, aero=False, h=h)
            b = simulate_ours(bare, x0, case.command(), steps, sampled=True, h=h)
            out.append(compare(case.name, "RotorPy aero off vs ours drag 0 (sampled)", a, b, x0,
                               predict=case.open_loop))
        else:
            first, second = pair.split("-")
            label = {"rotorpy-ours": "RotorPy vs ours (sampled 1 ms)",
                     "rotorpy-ours_cont": "RotorPy vs ours (continuous, as the FMU)",
                     "ours-ours_cont": "ours sampled vs continuous"}[pair]
            out.append(compare(case.name, label, get(first), get(second), x0,
                               predict=case.open_loop))
    return out


def outer_loop_summary(qp: dict, case: Case) -> str:
    """Final tracking errors [m] of the outer-loop case on both plants (aero on)."""
    model = OurModel(matched_params(qp))
    x0 = model.x_hover[:_NX_BODY].copy()
    steps = round(case.duration / H)
    rp = simulate_rotorpy(model, qp, x0, case.command(), steps, aero=True)
    ours = simulate_ours(model, x0, case.command(), steps, sampled=False)
    target = np.array(TARGET)
    return (f"  outer loop after {case.duration} s: ‖p − r‖ RotorPy "
            f"{np.linalg.norm(rp.pos[-1] - target):.3e} m, ours (continuous) "
            f"{np.linalg.norm(ours.pos[-1] - target):.3e} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="only the x step, RotorPy vs ours")
    args = parser.parse_args()
    qp = ROTORPY_CRAZYFLIE
    p = matched_params(qp)
    print(f"RotorPy crazyflie_params -> ours: mass {p.mass} kg, inertia {p.inertia} kg m2, "
          f"products {p.inertia_products}, arm {p.arm:.4f} m, torque_coeff {p.torque_coeff:.6f} m, "
          f"motor_tau {p.motor_tau} s, motor_thrust_max {p.motor_thrust_max:.5f} N, "
          f"drag_xy {p.drag_xy:.5f} 1/s, drag_z {p.drag_z:.5f} 1/s; gains att_p {p.att_p:.3f}, "
          f"att_rate_p {p.att_rate_p:.1f}, att_rate_d {p.att_rate_d:.3f}; "
          f"rotor order (ours 1..4 -> RotorPy index) {rotor_order(qp)}")
    print(f"RotorPy integrator: {_RK45}; inner-loop step h = {H} s\n")
    print("| case | pair | max ‖Δp‖ m | max ‖Δp − deficit offset‖ m | max Δattitude rad | max tilt ° "
          "| ‖p(end) − p0‖ m |")
    print("|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    todo = cases()[2:3] if args.quick else cases()
    for case in todo:
        pairs = ("rotorpy-ours",) if args.quick else ("rotorpy-ours", "rotorpy-ours_cont",
                                                         "ours-ours_cont", "nodrag")
        for c in run_case(case, qp=qp, pairs=pairs):
            print(c.row(), flush=True)
        if case.name.startswith("NI outer loop"):
            print(outer_loop_summary(qp, case), flush=True)
    if not args.quick:
        fine = run_case(cases()[2], qp=qp, pairs=("rotorpy-ours",), h=H / 4)[0]
        print(fine.row().replace("(sampled 1 ms)", "(sampled 0.25 ms)"))
    print(f"\nwall time {time.perf_counter() - t0:.1f} s (machine shared and loaded)")


if __name__ == "__main__":
    main()
