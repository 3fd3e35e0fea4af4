"""Would the paper's σ = 20 at 100 Hz with 10 ms latency fly on the stock-firmware Crazyflie?

Per setpoint interface of the ``crazyflie`` plant (attitude: cflib ``send_setpoint``;
velocity: ``send_velocity_world_setpoint`` with u integrated), on
``scenarios/exp1_crazyflie.toml``'s graph and N(s):

0. the velocity interface against a closed-form linear model of its cascade (continuous
   time; our own reduction, not the FMU): u → ∫ → velocity setpoint → velocity PID (kp 25,
   ki 1 deg per m/s) → attitude PID (6, 3) → rate PID (250, 500, 2.5 on the measurement,
   the gyro through its 80 Hz Butterworth) → mixer and battery compensation (linear:
   THRUST_MAX / 65535 N per count and motor, ±command/2 per motor) → rotor lag (the
   speed-up rate k1 + 2 k2 ω at hover) → pitch torque (arm/√2) → g θ − drag v; with
   u = σ N(s) λ p and a 2nd-order Padé latency: the largest stable σ, against the
   certificate's;
1. the certificate (the plant's agent model, :func:`niswarm.models.crazyflie_agent`): the
   spectral radius at σ = 20 for 0..3 steps of latency, the largest stable latency, and the
   σ range it allows per latency (bisected to 0.1 %; below the top it is stable down to
   σ → 0, checked at σ = 0.1);
2. the co-simulation, bisected over the latency the same way: the growth per step of the
   horizontal error envelope (static target and formation, agents started 1-2 cm off their
   slots, 16-bit motor PWM so that the 8-bit timer's limit cycle does not mask the linear
   growth) at each latency 0..3; the largest latency whose envelope does not grow;
3. the steady offset in 0.3 m/s wind along +x (the mean error over 100-120 s of a static
   target and formation, 8-bit PWM as the firmware; the velocity PIDs' integral, ki/kp =
   0.04 1/s, settles with a time constant near 28 s), at σ = 20, no latency, for the attitude interface and
   at a σ the certificate allows (5) with 10 ms latency for the velocity interface, each
   against the same run without wind;
4. the steady RMS ‖e‖ (over agents and time, 15-25 s) of the shipped ``exp1_crazyflie.toml``
   and ``exp2_crazyflie.toml``, and (60-120 s) of exp2_crazyflie through the velocity
   interface at σ = 5 with 10 ms latency;
5. the base station's hover-thrust trim on the attitude interface (``base_thrust_trim``,
   :func:`niswarm.models.pwm_floor_trim`: half a step of the 8-bit motor timer through the
   thrust fit's slope at hover): exp1_crazyflie and exp2_crazyflie without it and with it.

Run: ``python benchmarks/crazyflie_answer.py`` (about 4 min on one core; ``--part 5``: that
part alone).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np

from niswarm.models import (
    CrazyflieParams,
    SetpointInterface,
    crazyflie_agent,
    diagonal_blocks,
    discrete_agent_spectral_radius,
    pwm_floor_trim,
)
from niswarm.orchestrator import load_scenario, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_controller, scenario_topology

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _envelope_growth import envelope_growth  # noqa: E402 - the benchmarks folder is no package

ROOT = Path(__file__).resolve().parents[1]
EXP1 = ROOT / "scenarios" / "exp1_crazyflie.toml"
EXP2 = ROOT / "scenarios" / "exp2_crazyflie.toml"
LATENCIES = range(4)
WIND_RUN = (100.0, 120.0)  # s: the window of the wind runs (the velocity PIDs' integral mode has tau ~ 28 s)


def _variant(*, interface: int, sigma: float = 20.0, delay: int = 0, seconds: float = 25.0,
             pwm16: bool = False, wind: float = 0.0, offsets: bool = False) -> str:
    """exp1_crazyflie with a static target and formation and the given changes."""
    text = EXP1.read_text().replace("duration = 40.0", f"duration = {seconds}")
    # 16-bit PWM: no truncation, so no trim to make up for it
    extra = ", base_thrust_trim = 0.0, motor_pwm_bits = 16.0" if pwm16 else ""
    text = re.sub(r"parameters = \{ setpoint_interface = 0\.0(, base_thrust_trim = [0-9.]+)? \}",
                  lambda m: f"parameters = {{ setpoint_interface = {float(interface)}"
                            f"{'' if pwm16 else m.group(1) or ''}{extra} }}", text)
    text = text.replace("sigma = 20.0", f"sigma = {sigma}")
    text = text.replace("angular_rate = 0.02", "angular_rate = 0.0").replace("t_start = 25.0", "t_start = 1e6")
    if offsets:
        slots = [(1.02, 0.0), (0.0, 0.98), (-1.01, 0.01), (0.015, -0.995)]
        for old, (x, y) in zip(re.findall(r"position = \[[^\]]*\]\n", text)[:4], slots):
            text = text.replace(old, f"position = [{x}, {y}, 1.0]\n", 1)
    text = text.replace("[simulation]", f"[measurement]\ndelay_steps = {delay}\n\n[simulation]")
    if wind:
        text += f"\n[wind]\nmean = [{wind}, 0.0, 0.0]\n"
    return text


def _run(text: str) -> tuple[np.ndarray, np.ndarray]:
    loaded = loads_scenario(text, base_dir=ROOT / "scenarios", allow_unstable=True)
    rec = run_scenario(loaded, allow_unstable=True).recording
    return np.asarray(rec.t), np.asarray(rec.e)


def _steady(t: np.ndarray, e: np.ndarray, lo: float = 15.0, hi: float = 25.0) -> tuple[float, np.ndarray]:
    """(RMS over agents and time of ‖e_i‖, mean e (3,) over agents and time) in [lo, hi)."""
    k = (t >= lo) & (t < hi)
    return float(np.sqrt((e[k] ** 2).sum(axis=2).mean())), e[k].mean(axis=(0, 1))


def _bisect_sigma(rho: object, lo: float = 0.1, hi: float = 200.0) -> float:
    """The largest σ in [lo, hi] with rho(σ) < 1 (rho(lo) < 1 assumed; 0.1 % bracket)."""
    while hi / lo > 1.001:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)  # type: ignore[operator]
    return lo


def _cascade(p: CrazyflieParams, sigma: float, lam: float, delay: float) -> np.ndarray:
    """The closed-loop matrix of part 0 (module docstring) for one eigenvalue ``lam``."""
    names = ("p", "v", "th", "q", "dT", "iR", "iA", "iV", "vsp", "z", "qf", "qfd", "d1", "d2")
    ix = {k: i for i, k in enumerate(names)}
    n, deg = len(names), 180.0 / math.pi
    a = np.zeros((n, n))

    def row(**coef: float) -> np.ndarray:
        r = np.zeros(n)
        for k, c in coef.items():
            r[ix[k]] += c
        return r
    # the position seen after the latency: Padé(2) e^{-sT} = 1 - 2 a1 s / (s^2 + a1 s + a0)
    if delay > 0:
        a0, a1 = 12.0 / delay**2, 6.0 / delay
        a[ix["d1"], ix["d2"]] = 1.0
        a[ix["d2"]] = row(d1=-a0, d2=-a1, p=1.0)
        seen = row(p=1.0, d2=-2.0 * a1)
    else:
        a[ix["d1"], ix["d1"]] = a[ix["d2"], ix["d2"]] = -1.0  # unused, stable
        seen = row(p=1.0)
    # N(s) = -(s + 1)/(s + 10) = -(1 - 9/(s + 10)): z' = -10 z + seen, u = -σλ(seen - 9 z)
    a[ix["z"]] = seen + row(z=-10.0)
    a[ix["vsp"]] = -sigma * lam * (seen + row(z=-9.0))
    a[ix["p"]] = row(v=1.0)
    a[ix["v"]] = row(th=p.gravity, v=-p.drag_xy)
    a[ix["th"]] = row(q=1.0)
    c1, c2 = p.rpm2thrust_1, p.rpm2thrust_2
    omega = (-c1 + math.sqrt(c1 * c1 + c2 * p.mass * p.gravity)) / (2 * c2)  # rpm: T(omega) = m g / 4
    rate = p.rotor_up_1 + 2.0 * p.rotor_up_2 * omega
    a[ix["q"]] = row(dT=4.0 * p.arm / math.sqrt(2.0) / p.inertia[1])
    e_v = row(vsp=1.0, v=-1.0)
    th_des = p.vx_kp * e_v + row(iV=p.vx_ki)  # deg
    a[ix["iV"]] = e_v
    e_a = th_des + row(th=-deg)
    q_des = p.pitch_kp * e_a + row(iA=p.pitch_ki)  # deg/s
    a[ix["iA"]] = e_a
    e_r = q_des + row(qf=-deg)
    cmd = p.pitch_rate_kp * e_r + row(iR=p.pitch_rate_ki, qfd=-p.pitch_rate_kd * deg)
    a[ix["iR"]] = e_r
    a[ix["dT"]] = rate * p.thrust_max / 65535.0 * cmd / 2.0 + row(dT=-rate)
    wg = 2.0 * math.pi * p.gyro_lpf_cutoff
    a[ix["qf"]] = row(qfd=1.0)
    a[ix["qfd"]] = row(qf=-wg * wg, qfd=-math.sqrt(2.0) * wg, q=wg * wg)
    return a


def closed_form(eigs: np.ndarray, step: float) -> None:
    """Print part 0."""
    p = CrazyflieParams(setpoint_interface=float(SetpointInterface.VELOCITY))
    for d in (0, 1):
        top = _bisect_sigma(lambda s, d=d: max(float(np.max(np.linalg.eigvals(_cascade(p, s, lam, d * step)).real))
                                               for lam in eigs) + 1.0)
        print(f"  velocity, horizontal, latency {d} ({1000 * d * step:g} ms): closed-form cascade stable for "
              f"sigma < {top:.3g}")


def certificate(eigs: np.ndarray, controller: object, step: float) -> dict[SetpointInterface, int]:
    """Print part 1; the largest stable latency per interface (-1: none)."""
    largest: dict[SetpointInterface, int] = {}
    for interface in SetpointInterface:
        agents = crazyflie_agent(CrazyflieParams(setpoint_interface=float(interface)), step=step)
        worst = -1 + len(LATENCIES)
        for axis, agent in agents.items():
            def rho(sigma: float, d: int, a: object = agent) -> float:
                return discrete_agent_spectral_radius(a, controller, sigma=sigma, eigenvalues=eigs, delay_steps=d)
            at20 = [rho(20.0, d) for d in LATENCIES]
            stable = [r < 1.0 for r in at20]
            top = (stable.index(False) - 1) if False in stable else len(LATENCIES) - 1
            worst = min(worst, top)
            ranges = []
            for d in LATENCIES:
                low_ok = rho(0.1, d) < 1.0
                ranges.append(f"{_bisect_sigma(lambda s, d=d: rho(s, d)):.3g}" if low_ok else "none")
            print(f"  {interface.name.lower():9s} {axis:10s} rho(sigma=20, latency 0..3) = "
                  + ", ".join(f"{r:.5f}" for r in at20)
                  + f"; largest stable latency {top if top >= 0 else 'none'}; sigma in (0, x) with x = "
                  + ", ".join(ranges) + " at latency 0..3")
        largest[interface] = worst
    return largest


def cosimulation(step: float) -> None:
    """Print part 2."""
    for interface in SetpointInterface:
        growth = []
        for d in LATENCIES:
            t, e = _run(_variant(interface=interface, delay=d, pwm16=True, offsets=True, seconds=30.0))
            growth.append(envelope_growth(t, e, 5.0, 30.0, step, finite_only=True))
        grows = [g > 0 for g in growth]
        top = (grows.index(True) - 1) if True in grows else len(LATENCIES) - 1
        print(f"  {interface.name.lower():9s} envelope growth per step (latency 0..3) = "
              + ", ".join(f"{g:+.2e}" for g in growth)
              + f"; largest latency without growth {top if top >= 0 else 'none'}")


def wind() -> None:
    """Print part 3."""
    for interface, sigma, delay in ((SetpointInterface.ATTITUDE, 20.0, 0), (SetpointInterface.VELOCITY, 5.0, 1)):
        calm = _steady(*_run(_variant(interface=interface, sigma=sigma, delay=delay, seconds=WIND_RUN[1])), *WIND_RUN)
        windy = _steady(*_run(_variant(interface=interface, sigma=sigma, delay=delay, wind=0.3, seconds=WIND_RUN[1])),
                        *WIND_RUN)
        off = windy[1] - calm[1]
        print(f"  {interface.name.lower():9s} sigma {sigma:g}, latency {delay}: steady RMS |e| "
              f"{100 * calm[0]:.2f} cm calm, "
              f"{100 * windy[0]:.2f} cm in 0.3 m/s wind; mean e calm {np.round(100 * calm[1], 2).tolist()} cm, "
              f"wind offset {np.round(100 * off, 2).tolist()} cm")


def _velocity_exp2() -> str:
    """exp2_crazyflie through the velocity interface at a σ the certificate allows (5), with
    the radio's 10 ms latency, for 120 s."""
    text = EXP2.read_text().replace("setpoint_interface = 0.0,", "setpoint_interface = 1.0,")
    text = text.replace("\nsigma = 20.0", "\nsigma = 5.0").replace("duration = 40.0 ", "duration = 120.0 ")
    return re.sub(r"\ndelay_steps = 0 [^\n]*", "\ndelay_steps = 1", text)


def shipped() -> None:
    """Print part 4."""
    runs = [(EXP1.name, load_scenario(EXP1), (15.0, 25.0)), (EXP2.name, load_scenario(EXP2), (15.0, 25.0)),
            ("exp2_crazyflie, velocity interface, sigma 5, latency 1", loads_scenario(_velocity_exp2()), (60.0, 120.0))]
    for name, loaded, window in runs:
        rec = run_scenario(loaded).recording
        rms, mean = _steady(np.asarray(rec.t), np.asarray(rec.e), *window)
        print(f"  {name}: steady RMS |e| ({window[0]:g}-{window[1]:g} s) {100 * rms:.2f} cm, "
              f"mean e {np.round(100 * mean, 2).tolist()} cm")


def _with_trim(path: Path, trim: float) -> str:
    """The scenario's text with its plant's ``base_thrust_trim`` set to ``trim``."""
    text, n = re.subn(r"base_thrust_trim = [0-9.]+", f"base_thrust_trim = {trim!r}", path.read_text())
    return text if n else text.replace("parameters = { ", f"parameters = {{ base_thrust_trim = {trim!r}, ", 1)


def trim() -> None:
    """Print part 5."""
    p = CrazyflieParams()
    value = pwm_floor_trim(mass=p.mass, gravity=p.gravity, thrust_max=p.thrust_max,
                           vmotor2thrust=p.vmotor2thrust, battery_voltage=p.battery_voltage,
                           pwm_bits=p.motor_pwm_bits)
    print(f"  pwm_floor_trim of the defaults: {value:.1f} counts")
    for path in (EXP1, EXP2):
        for t in (0.0, round(value, 1)):
            rec = run_scenario(loads_scenario(_with_trim(path, t), base_dir=ROOT / "scenarios")).recording
            rms, mean = _steady(np.asarray(rec.t), np.asarray(rec.e))
            print(f"  {path.name}, base_thrust_trim {t:g}: steady RMS |e| (15-25 s) {100 * rms:.2f} cm, "
                  f"mean e {np.round(100 * mean, 2).tolist()} cm", flush=True)


def main() -> None:
    """Print the parts (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", type=int, choices=[5], help="print part 5 (the trim) alone")
    part = parser.parse_args().part
    if part == 5:
        print("5. the base station's hover-thrust trim (attitude interface)")
        trim()
        return
    sc = load_scenario(EXP1).scenario
    eigs = np.concatenate([np.linalg.eigvalsh(b) for b in diagonal_blocks(scenario_topology(sc))])
    step = sc.simulation.communication_step
    print(f"{EXP1.name} graph: eig(L_ii) = {np.round(eigs, 4).tolist()}, step {step:g} s")
    print("0. velocity interface: closed-form linear cascade")
    closed_form(eigs, step)
    print("1. certificate")
    certificate(eigs, scenario_controller(sc), step)
    print("2. co-simulation over the latency (sigma 20, 16-bit PWM)")
    cosimulation(step)
    print("3. steady wind offset, 0.3 m/s along +x (8-bit PWM)")
    wind()
    print("4. shipped scenarios")
    shipped()
    print("5. the base station's hover-thrust trim (attitude interface)")
    trim()


if __name__ == "__main__":
    main()
