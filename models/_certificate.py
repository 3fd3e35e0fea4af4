"""Stability certificate of the NI group formation scheme (Theorem 2) for one scenario.

Per axis, agent ``i`` is a double integrator ``p'' = u`` driven by ``u = sigma N(s) xi``
with ``xi = L_f (p - h) + L_tau r`` (positive feedback).  Because ``L_f`` is block lower
triangular (Assumption 2), the closed loop's modes are those of each diagonal block
``L_ii``; for an eigenvalue ``lam`` of ``L_ii`` they are the roots of

    s^2 den(s) - sigma lam num(s) = 0.

The sampled-data check models a co-simulation master with communication step ``h``:
``xi_k`` from ``p(t_k)``, ``u_k = sigma (C x_c,k + D xi_k)`` held over the step, the
double integrator and ``N(s)`` (input ``xi_k`` held) discretised exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._graph import (AssumptionReport, FormationCheck, SingularLaplacianError, Topology,
                     check_assumptions, check_formation_weights, diagonal_blocks, laplacians)
from ._ni import NIReport, check_sni
from ._tf import StateSpace, TransferFunction, discretise_zoh, realise

__all__ = [
    "Certificate",
    "CertificateError",
    "GroupStability",
    "ModeStability",
    "SampledDataCheck",
    "SigmaSweep",
    "closed_loop_roots",
    "certificate",
    "largest_stable_step",
    "sampled_spectral_radius",
    "stable_sigma_range",
]

FloatArray = NDArray[np.float64]
NETWORK = "<network>"


class CertificateError(ValueError):
    """Invalid input to the certificate (sigma, step or a non-SISO controller)."""


def _siso_ss(controller: TransferFunction | StateSpace) -> StateSpace:
    ss = realise(controller) if isinstance(controller, TransferFunction) else controller
    if not ss.is_siso:
        raise CertificateError(f"'controller' must be SISO (applied per axis); got "
                               f"{ss.n_outputs} outputs x {ss.n_inputs} inputs")
    return ss


def _positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise CertificateError(f"'{name}' must be > 0 (got {value})")


def closed_loop_roots(controller: TransferFunction | StateSpace, *, sigma: float,
                      eigenvalue: complex) -> NDArray[np.complex128]:
    """Closed-loop poles of ``1/s^2`` with ``u = sigma N(s) lam p`` (positive feedback).

    Transfer function: roots of ``s^2 den(s) - sigma lam num(s)`` (after cancelling
    common roots of ``N``).  State space: eigenvalues of
    ``[[0, 1, 0], [sigma D lam, 0, sigma C], [B lam, 0, A]]`` (the same polynomial for a
    minimal realisation; hidden controller modes included otherwise).
    """
    if isinstance(controller, TransferFunction):
        tf = controller.minimal()
        poly = np.polysub(np.polymul([1.0, 0.0, 0.0], tf.den),
                          sigma * eigenvalue * np.asarray(tf.num))
        return np.roots(poly).astype(complex)
    ss = _siso_ss(controller)
    return np.linalg.eigvals(_continuous_mode_matrix(ss, sigma, eigenvalue)).astype(complex)


def _continuous_mode_matrix(ss: StateSpace, sigma: float, lam: complex) -> NDArray[Any]:
    n = ss.n_states
    M = np.zeros((n + 2, n + 2), dtype=_dtype(lam))
    M[0, 1] = 1.0
    M[1, 0] = sigma * ss.D[0, 0] * lam
    M[1, 2:] = sigma * ss.C[0]
    M[2:, 0] = ss.B[:, 0] * lam
    M[2:, 2:] = ss.A
    return M


def _dtype(lam: complex) -> type:
    return complex if np.imag(lam) != 0 else float


def _sampled_mode_matrix(ss: StateSpace, sigma: float, lam: complex, step: float,
                         Ad: FloatArray, Bd: FloatArray) -> NDArray[Any]:
    n = ss.n_states
    h = step
    d, c = sigma * ss.D[0, 0] * lam, sigma * ss.C[0]
    M = np.zeros((n + 2, n + 2), dtype=_dtype(lam))
    M[0, 0] = 1.0 + 0.5 * h * h * d
    M[0, 1] = h
    M[0, 2:] = 0.5 * h * h * c
    M[1, 0] = h * d
    M[1, 1] = 1.0
    M[1, 2:] = h * c
    M[2:, 0] = Bd[:, 0] * lam
    M[2:, 2:] = Ad
    return M


def sampled_spectral_radius(controller: TransferFunction | StateSpace, *, sigma: float,
                            eigenvalues: NDArray[Any], step: float) -> float:
    """Largest spectral radius over ``eigenvalues`` of the exact sampled-data loop.

    State ``(p, v, x_c)`` per mode; ``step`` [s] is the communication step.
    """
    _positive("step", step)
    ss = _siso_ss(controller)
    Ad, Bd = discretise_zoh(ss, step)
    return max(float(np.max(np.abs(np.linalg.eigvals(
        _sampled_mode_matrix(ss, sigma, lam, step, Ad, Bd))))) for lam in eigenvalues)


def largest_stable_step(controller: TransferFunction | StateSpace, *, sigma: float,
                        eigenvalues: NDArray[Any], step_min: float = 1e-5,
                        step_max: float = 10.0, n_scan: int = 400,
                        rtol: float = 1e-6) -> float | None:
    """Largest communication step [s] below which the sampled loop is stable.

    Scans ``n_scan`` log-spaced steps in ``[step_min, step_max]`` for the *first* step
    with spectral radius >= 1, then bisects between it and the previous (stable) scan
    point to relative tolerance ``rtol``.  Returns ``None`` when every scanned step is
    stable, ``0.0`` when even ``step_min`` is unstable.  Stability windows beyond the
    first crossing are ignored on purpose: steps above the returned value are unsafe.
    """
    steps = np.logspace(np.log10(step_min), np.log10(step_max), n_scan)

    def radius(h: float) -> float:
        return sampled_spectral_radius(controller, sigma=sigma, eigenvalues=eigenvalues,
                                       step=h)

    prev = None
    for h in steps:
        if radius(float(h)) >= 1.0:
            if prev is None:
                return 0.0
            lo, hi = prev, float(h)
            while hi - lo > rtol * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
            return lo
        prev = float(h)
    return None


@dataclass(frozen=True, slots=True)
class SigmaSweep:
    """Continuous-time stability over a log grid of ``sigma`` values."""

    sigmas: tuple[float, ...]
    max_real_part: tuple[float, ...]
    all_stable: bool
    unstable_sigmas: tuple[float, ...]


def stable_sigma_range(controller: TransferFunction | StateSpace, *,
                       eigenvalues: NDArray[Any], sigma_min: float = 1e-2,
                       sigma_max: float = 1e4, n: int = 241) -> SigmaSweep:
    """Largest closed-loop real part for ``n`` log-spaced ``sigma`` in ``[min, max]``."""
    _positive("sigma_min", sigma_min)
    sigmas = np.logspace(np.log10(sigma_min), np.log10(sigma_max), n)
    worst = [max(float(np.max(closed_loop_roots(controller, sigma=float(s),
                                                 eigenvalue=lam).real))
                 for lam in eigenvalues) for s in sigmas]
    unstable = tuple(float(s) for s, w in zip(sigmas, worst) if w >= 0)
    return SigmaSweep(tuple(float(s) for s in sigmas), tuple(worst), not unstable, unstable)


@dataclass(frozen=True, slots=True)
class ModeStability:
    """One eigenvalue ``lam`` of ``L_ii``: closed-loop roots and sampled radius at ``step``."""

    eigenvalue: complex
    roots: tuple[complex, ...]
    slowest: complex
    stable: bool
    spectral_radius: float


@dataclass(frozen=True, slots=True)
class GroupStability:
    """All modes of one group (``group == "<network>"``: eig(L_f) when groups cycle)."""

    group: str
    modes: tuple[ModeStability, ...]

    @property
    def stable(self) -> bool:
        return all(m.stable for m in self.modes)

    @property
    def slowest(self) -> ModeStability:
        return max(self.modes, key=lambda m: m.slowest.real)

    @property
    def spectral_radius(self) -> float:
        return max(m.spectral_radius for m in self.modes)


@dataclass(frozen=True, slots=True)
class SampledDataCheck:
    """Sampled-data loop at ``step`` [s]; ``max_stable_step`` None: stable up to 10 s."""

    step: float
    spectral_radius: float
    max_stable_step: float | None

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0


@dataclass(frozen=True, slots=True, eq=False)
class Certificate:
    """Theorem 2's conditions and the closed-loop figures for one scenario."""

    controller: str
    sigma: float
    ni: NIReport
    assumptions: AssumptionReport
    formation: tuple[FormationCheck, ...]
    groups: tuple[GroupStability, ...]
    sampled: SampledDataCheck
    notes: tuple[str, ...]

    @property
    def dc_gain(self) -> float | None:
        dc = self.ni.dc_gain
        return None if dc is None else float(np.asarray(dc).ravel()[0])

    @property
    def continuous_stable(self) -> bool:
        return all(g.stable for g in self.groups)

    @property
    def slowest(self) -> tuple[str, ModeStability]:
        """``(group, mode)`` holding the closed-loop pole with the largest real part."""
        group = max(self.groups, key=lambda g: g.slowest.slowest.real)
        return group.group, group.slowest

    @property
    def ok(self) -> bool:
        return (self.ni.ok and self.assumptions.ok and self.continuous_stable
                and self.sampled.stable)

    def problems(self) -> tuple[str, ...]:
        """One human message per failed condition (empty when ``ok``)."""
        out = [f.message for f in self.ni.failures]
        out += [r.message for r in self.assumptions.results if not r.ok]
        out += [f"group '{g.group}': closed-loop pole {_cstr(m.slowest)} for eigenvalue "
                f"{_cstr(m.eigenvalue)} is not in Re s < 0"
                for g in self.groups for m in g.modes if not m.stable]
        if not self.sampled.stable:
            out.append(f"sampled-data loop unstable at step {self.sampled.step:g} s "
                       f"(spectral radius {self.sampled.spectral_radius:.6g})")
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (complex numbers as ``{"re": .., "im": ..}``)."""
        group, mode = self.slowest
        return {
            "ok": self.ok,
            "controller": self.controller,
            "sigma": self.sigma,
            "sni": {"ok": self.ni.sni, "failures": [
                {"condition": f.condition.value, "omega": f.omega, "message": f.message,
                 "band": list(f.band) if f.band else None} for f in self.ni.failures],
                "poles": [_cjson(p) for p in self.ni.poles]},
            "dc_gain": self.dc_gain,
            "dc_gain_negative": self.ni.dc_gain_negative,
            "assumptions": {
                "ok": self.assumptions.ok,
                "group_order": list(self.assumptions.group_order)
                if self.assumptions.group_order else None,
                "results": [{"assumption": r.assumption.value, "ok": r.ok,
                             "subject": r.subject, "message": r.message, "value": r.value}
                            for r in self.assumptions.results]},
            "formation": [{"group": f.group, "agents": list(f.agents),
                           "eta": _clean(f.eta).tolist(),
                           "closed_form": _clean(f.closed_form).tolist(),
                           "rows_agree": f.rows_agree,
                           "matches_closed_form": f.matches_closed_form,
                           "message": f.message} for f in self.formation],
            "groups": [{"group": g.group, "stable": g.stable, "modes": [
                {"eigenvalue": _cjson(m.eigenvalue), "roots": [_cjson(r) for r in m.roots],
                 "slowest": _cjson(m.slowest), "stable": m.stable,
                 "spectral_radius": m.spectral_radius} for m in g.modes]}
                for g in self.groups],
            "slowest_pole": {"group": group, "eigenvalue": _cjson(mode.eigenvalue),
                             "pole": _cjson(mode.slowest)},
            "sampled": {"step": self.sampled.step,
                        "spectral_radius": self.sampled.spectral_radius,
                        "stable": self.sampled.stable,
                        "max_stable_step": self.sampled.max_stable_step},
            "notes": list(self.notes),
            "problems": list(self.problems()),
        }


def certificate(*, controller: TransferFunction | StateSpace, sigma: float,
                topology: Topology, step: float) -> Certificate:
    """Check Theorem 2's conditions and compute the closed-loop figures.

    ``sigma`` > 0 is the control gain, ``step`` [s] the communication step.  Modes are
    taken per group from the eigenvalues of ``L_ii`` (block triangular ``L_f``); when
    the groups form a cycle (Assumption 2 fails) the eigenvalues of the whole ``L_f``
    are used instead (group ``"<network>"``).  The largest stable step comes from
    :func:`largest_stable_step` (scan, then bisection on the first crossing).
    """
    _positive("sigma", sigma)
    _positive("step", step)
    ss = _siso_ss(controller)
    assumptions = check_assumptions(topology)
    notes: list[str] = []
    try:
        formation = check_formation_weights(topology)
    except SingularLaplacianError as exc:
        formation = ()
        notes.append(str(exc))
    notes += [f.message for f in formation if not f.rows_agree]
    eig_sets = _mode_eigenvalues(topology, assumptions)
    Ad, Bd = discretise_zoh(ss, step)
    groups = tuple(GroupStability(name, tuple(
        _mode(controller, ss, sigma, lam, step, Ad, Bd) for lam in eigs))
        for name, eigs in eig_sets)
    all_eigs = np.concatenate([e for _, e in eig_sets])
    radius = max(g.spectral_radius for g in groups)
    max_step = largest_stable_step(ss, sigma=sigma, eigenvalues=all_eigs)
    return Certificate(str(controller) if isinstance(controller, TransferFunction)
                       else "state space", float(sigma), check_sni(controller), assumptions,
                       formation, groups, SampledDataCheck(float(step), radius, max_step),
                       tuple(notes))


def _mode_eigenvalues(topology: Topology,
                      assumptions: AssumptionReport) -> list[tuple[str, NDArray[Any]]]:
    if assumptions.group_order is None:
        L_f = laplacians(topology).L_f.toarray()
        return [(NETWORK, np.linalg.eigvals(L_f))]
    blocks = dict(zip(topology.group_names, diagonal_blocks(topology)))
    return [(name, np.linalg.eigvalsh(blocks[name])) for name in assumptions.group_order]


def _mode(controller: TransferFunction | StateSpace, ss: StateSpace, sigma: float,
          lam: complex, step: float, Ad: FloatArray, Bd: FloatArray) -> ModeStability:
    roots = closed_loop_roots(controller, sigma=sigma,
                              eigenvalue=lam if np.imag(lam) != 0 else float(np.real(lam)))
    slowest = _slowest(roots)
    rho = float(np.max(np.abs(np.linalg.eigvals(
        _sampled_mode_matrix(ss, sigma, lam, step, Ad, Bd)))))
    lam_out = complex(lam) if np.iscomplexobj(lam) and np.imag(lam) != 0 else float(np.real(lam))
    return ModeStability(lam_out, tuple(complex(r) for r in sorted(roots, key=_root_key)),
                         slowest, bool(slowest.real < 0), rho)


def _slowest(roots: NDArray[np.complex128]) -> complex:
    """Root with the largest real part (of a conjugate pair: the one with Im >= 0)."""
    if roots.size == 0:
        return complex(-np.inf)
    top = np.max(roots.real)
    near = roots[roots.real >= top - 1e-9 * max(1.0, abs(top))]
    return complex(near[int(np.argmax(near.imag))])


def _root_key(z: complex) -> tuple[float, float]:
    return (-z.real, z.imag)


def _cjson(z: complex | float) -> dict[str, float]:
    z = complex(z)
    return {"re": z.real, "im": z.imag}


def _clean(a: FloatArray) -> FloatArray:
    return np.where(np.abs(a) < 1e-12, 0.0, a) + 0.0


def _cstr(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.6g}{z.imag:+.6g}j" if z.imag else f"{z.real:.6g}"
