"""Closed-loop stability of one mode of the network, continuous and sampled-data.

Per axis and per eigenvalue ``lam`` of ``L_ii``, a double integrator ``p'' = u`` with
``u = sigma N(s) lam p`` (positive feedback).  Continuous time: roots of
``s^2 den(s) - sigma lam num(s)``.  Sampled data with communication step ``h``: ``xi_k``
from ``p(t_k)``, ``u_k = sigma (C x_c,k + D xi_k)`` held over the step, the double
integrator and ``N(s)`` (input held) discretised exactly; state ``(p, v, x_c)``.

Every function takes an optional ``agent`` (a SISO strictly proper ``p / u``, e.g. one axis
of :func:`quadcopter_agent`): the same loop with that agent in place of the double
integrator (:mod:`._agent_loop`); ``agent=None`` is the double integrator, computed as
before.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._agent_loop import _scalar, agent_closed_loop_roots, agent_mode_matrices, agent_mode_matrix, agent_state_space
from ._tf import StateSpace, TransferFunction, discretise_zoh, realise

Agent = TransferFunction | StateSpace | None

__all__ = [
    "CertificateError",
    "SigmaSweep",
    "closed_loop_roots",
    "delayed_spectral_radius",
    "largest_stable_delay",
    "largest_stable_step",
    "mode_radii",
    "mode_spectral_radius",
    "positive",
    "sampled_mode_matrices",
    "sampled_mode_matrix",
    "sampled_spectral_radius",
    "siso_state_space",
    "spectral_radius_map",
    "stable_sigma_range",
]

FloatArray = NDArray[np.float64]


class CertificateError(ValueError):
    """Invalid input to the certificate (sigma, step or a non-SISO controller)."""


def siso_state_space(controller: TransferFunction | StateSpace) -> StateSpace:
    """Minimal realisation of a transfer function, or the SISO state space itself."""
    ss = realise(controller) if isinstance(controller, TransferFunction) else controller
    if not ss.is_siso:
        raise CertificateError(f"'controller' must be SISO (applied per axis); got "
                               f"{ss.n_outputs} outputs x {ss.n_inputs} inputs")
    return ss


def positive(name: str, value: float) -> None:
    """Raise :class:`CertificateError` unless ``value`` is finite and > 0."""
    if not (np.isfinite(value) and value > 0):
        raise CertificateError(f"'{name}' must be > 0 (got {value})")


def closed_loop_roots(controller: TransferFunction | StateSpace, *, sigma: float,
                      eigenvalue: complex, agent: Agent = None) -> NDArray[np.complex128]:
    """Closed-loop poles of ``1/s^2`` with ``u = sigma N(s) lam p`` (positive feedback).

    Transfer function: roots of ``s^2 den(s) - sigma lam num(s)`` (after cancelling
    common roots of ``N``).  State space: eigenvalues of
    ``[[0, 1, 0], [sigma D lam, 0, sigma C], [B lam, 0, A]]`` (the same polynomial for a
    minimal realisation; hidden controller modes included otherwise).  With an ``agent``
    ``P(s)``: the eigenvalues of the loop of ``P`` and a realisation of ``N``.
    """
    if agent is not None:
        return agent_closed_loop_roots(agent_state_space(agent), siso_state_space(controller),
                                       sigma=sigma, eigenvalue=eigenvalue)
    if isinstance(controller, TransferFunction):
        return minimal_loop_roots(controller.minimal(), sigma=sigma, eigenvalue=eigenvalue)
    ss = siso_state_space(controller)
    return np.linalg.eigvals(_continuous_mode_matrix(ss, sigma, eigenvalue)).astype(complex)


def minimal_loop_roots(tf: TransferFunction, *, sigma: float,
                       eigenvalue: complex) -> NDArray[np.complex128]:
    """:func:`closed_loop_roots` of the double integrator given ``N(s)``'s
    ``TransferFunction.minimal()`` (computed once for every mode of a certificate)."""
    poly = np.polysub(np.polymul([1.0, 0.0, 0.0], tf.den), sigma * eigenvalue * np.asarray(tf.num))
    return np.roots(poly).astype(complex)


def _continuous_mode_matrix(ss: StateSpace, sigma: float, lam: complex) -> NDArray[Any]:
    n, lam = ss.n_states, _scalar(lam)
    M = np.zeros((n + 2, n + 2), dtype=_dtype(lam))
    M[0, 1] = 1.0
    M[1, 0] = sigma * ss.D[0, 0] * lam
    M[1, 2:] = sigma * ss.C[0]
    M[2:, 0] = ss.B[:, 0] * lam
    M[2:, 2:] = ss.A
    return M


def _dtype(lam: complex) -> type:
    return complex if np.imag(lam) != 0 else float


_STACK = 512  # mode matrices per stacked eigvals call (bounds the memory of a large group)


def mode_radii(build: Callable[[Any], NDArray[Any]], eigenvalues: Iterable[Any],
               build_real: Callable[[FloatArray], NDArray[np.float64]] | None = None) -> FloatArray:
    """``float(np.max(np.abs(np.linalg.eigvals(build(lam)))))`` for each of ``eigenvalues``,
    the matrices of one dtype and size in one stacked ``eigvals`` call (per chunk of
    :data:`_STACK`): the same LAPACK routine on the same matrices, so the same bits, without
    numpy's per-call overhead, which was most of a large group's certificate.
    ``build_real``: the stack of ``build(lam)`` for real ``lam`` at once, entry for entry
    the same arithmetic (tests/test_internals_certificate_stacked.py checks the bits)."""
    lam = list(eigenvalues)
    out = np.empty(len(lam))
    for start in range(0, len(lam), _STACK):
        chunk = lam[start:start + _STACK]
        real = [i for i, v in enumerate(chunk) if np.imag(v) == 0]
        if build_real is not None and len(real) == len(chunk):
            z = np.linalg.eigvals(build_real(np.array([float(np.real(v)) for v in chunk])))
            out[start:start + len(chunk)] = np.max(np.abs(z), axis=-1)
            continue
        mats = [build(v) for v in chunk]
        kinds: dict[tuple[Any, tuple[int, ...]], list[int]] = {}
        for i, m in enumerate(mats):
            kinds.setdefault((m.dtype, m.shape), []).append(i)
        for idx in kinds.values():
            z = np.linalg.eigvals(np.stack([mats[i] for i in idx]))
            out[start + np.asarray(idx)] = np.max(np.abs(z), axis=-1)
    return out




def sampled_mode_matrix(ss: StateSpace, sigma: float, lam: complex, step: float,
                         Ad: FloatArray, Bd: FloatArray) -> NDArray[Any]:
    n, lam = ss.n_states, _scalar(lam)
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


def sampled_mode_matrices(ss: StateSpace, sigma: float, lam: FloatArray, step: float,
                          Ad: FloatArray, Bd: FloatArray, delay: int = 0) -> FloatArray:
    """:func:`sampled_mode_matrix` (``delay`` > 0: ``_delayed_mode_matrix``) of every real
    ``lam`` at once, shape ``(len(lam), size, size)``, with the same operations per entry."""
    n, h, k = ss.n_states, step, lam.size
    d, c = sigma * ss.D[0, 0] * lam, sigma * ss.C[0]
    if delay == 0:
        M = np.zeros((k, n + 2, n + 2))
        M[:, 0, 0] = 1.0 + 0.5 * h * h * d
        M[:, 0, 1] = h
        M[:, 0, 2:] = 0.5 * h * h * c
        M[:, 1, 0] = h * d
        M[:, 1, 1] = 1.0
        M[:, 1, 2:] = h * c
        M[:, 2:, 0] = Bd[:, 0][None, :] * lam[:, None]
        M[:, 2:, 2:] = Ad
        return M
    size = n + 2 + delay
    seen = size - 1
    M = np.zeros((k, size, size))
    M[:, 0, 0], M[:, 0, 1], M[:, 0, 2:n + 2], M[:, 0, seen] = 1.0, h, 0.5 * h * h * c, 0.5 * h * h * d
    M[:, 1, 1], M[:, 1, 2:n + 2], M[:, 1, seen] = 1.0, h * c, h * d
    M[:, 2:n + 2, 2:n + 2] = Ad
    M[:, 2:n + 2, seen] += Bd[:, 0][None, :] * lam[:, None]
    M[:, n + 2, 0] = 1.0
    for j in range(1, delay):
        M[:, n + 2 + j, n + 1 + j] = 1.0
    return M


def sampled_spectral_radius(controller: TransferFunction | StateSpace, *, sigma: float,
                            eigenvalues: NDArray[Any], step: float, agent: Agent = None) -> float:
    """Largest spectral radius over ``eigenvalues`` of the exact sampled-data loop.

    State ``(p, v, x_c)`` per mode (``(x_agent, x_c)`` with an ``agent``); ``step`` [s] is
    the communication step.
    """
    positive("step", step)
    if agent is not None:
        return delayed_spectral_radius(controller, sigma=sigma, eigenvalues=eigenvalues,
                                       step=step, delay_steps=0, agent=agent)
    ss = siso_state_space(controller)
    Ad, Bd = discretise_zoh(ss, step)
    return max(mode_radii(lambda lam: sampled_mode_matrix(ss, sigma, lam, step, Ad, Bd), eigenvalues,
                          lambda lam: sampled_mode_matrices(ss, sigma, lam, step, Ad, Bd)).tolist())


def spectral_radius_map(controller: TransferFunction | StateSpace, *, sigmas: ArrayLike,
                        steps: ArrayLike, eigenvalues: ArrayLike) -> FloatArray:
    """:func:`sampled_spectral_radius` on a grid: ``out[i, j]`` for ``sigmas[i]`` and
    ``steps[j]`` [s], the largest over ``eigenvalues``.

    The same mode matrices with the same arithmetic, built for all ``sigma`` and modes
    of one step at once and discretised once per step (fast enough for 200 x 200).

    Returns:
        Array of shape ``(len(sigmas), len(steps))``.
    """
    sig = np.asarray(sigmas, dtype=float).ravel()
    hs = np.asarray(steps, dtype=float).ravel()
    lam = np.asarray(eigenvalues).ravel()
    lam = lam.astype(complex) if np.iscomplexobj(lam) and np.any(lam.imag != 0) else lam.real.astype(float)
    for s in sig:
        positive("sigma", float(s))
    ss = siso_state_space(controller)
    n = ss.n_states
    out = np.empty((sig.size, hs.size))
    d = (sig[:, None] * ss.D[0, 0]) * lam[None, :]                  # (S, L)
    c = sig[:, None, None] * ss.C[0][None, None, :]                 # (S, 1, n)
    for j, h in enumerate(hs):
        positive("step", float(h))
        Ad, Bd = discretise_zoh(ss, float(h))
        M = np.zeros((sig.size, lam.size, n + 2, n + 2), dtype=lam.dtype)
        M[..., 0, 0] = 1.0 + 0.5 * h * h * d
        M[..., 0, 1] = h
        M[..., 0, 2:] = 0.5 * h * h * c
        M[..., 1, 0] = h * d
        M[..., 1, 1] = 1.0
        M[..., 1, 2:] = h * c
        M[..., 2:, 0] = Bd[:, 0][None, None, :] * lam[None, :, None]
        M[..., 2:, 2:] = Ad
        out[:, j] = np.max(np.abs(np.linalg.eigvals(M)), axis=(1, 2))
    return out


def mode_spectral_radius(ss: StateSpace, *, sigma: float, eigenvalue: complex, step: float,
                         Ad: FloatArray, Bd: FloatArray) -> float:
    """Spectral radius of one mode's sampled loop, given ``discretise_zoh(ss, step)``."""
    M = sampled_mode_matrix(ss, sigma, eigenvalue, step, Ad, Bd)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _delayed_mode_matrix(ss: StateSpace, sigma: float, lam: complex, step: float,
                         Ad: FloatArray, Bd: FloatArray, delay: int) -> NDArray[Any]:
    """The sampled loop whose controller sees p of ``delay`` steps ago: state
    ``(p_k, v_k, x_c,k, p_{k-1}, ..., p_{k-delay})``."""
    if delay == 0:
        return sampled_mode_matrix(ss, sigma, lam, step, Ad, Bd)
    n, h, lam = ss.n_states, step, _scalar(lam)
    size = n + 2 + delay
    seen = size - 1  # the column of p_{k-delay}
    d, c = sigma * ss.D[0, 0] * lam, sigma * ss.C[0]
    M = np.zeros((size, size), dtype=_dtype(lam))
    M[0, 0], M[0, 1], M[0, 2:n + 2], M[0, seen] = 1.0, h, 0.5 * h * h * c, 0.5 * h * h * d
    M[1, 1], M[1, 2:n + 2], M[1, seen] = 1.0, h * c, h * d
    M[2:n + 2, 2:n + 2] = Ad
    M[2:n + 2, seen] += Bd[:, 0] * lam
    M[n + 2, 0] = 1.0  # p_{k-1} <- p_k
    for j in range(1, delay):
        M[n + 2 + j, n + 1 + j] = 1.0  # p_{k-j-1} <- p_{k-j}
    return M


def delayed_spectral_radius(controller: TransferFunction | StateSpace, *, sigma: float,
                            eigenvalues: NDArray[Any], step: float, delay_steps: int,
                            agent: Agent = None) -> float:
    """Largest spectral radius over ``eigenvalues`` of the sampled loop with a pure
    latency: the controller's input xi_k is computed from the positions of
    ``delay_steps`` communication points ago (the master's ``measurement.delay_steps``);
    ``agent``: see the module docstring.

    Raises:
        CertificateError: when ``delay_steps`` < 0 or ``step`` <= 0.
    """
    positive("step", step)
    if delay_steps < 0:
        raise CertificateError(f"'delay_steps' must be >= 0 (got {delay_steps})")
    ss = siso_state_space(controller)
    Ad, Bd = discretise_zoh(ss, step)
    if agent is not None:
        plant = agent_state_space(agent)
        zoh = discretise_zoh(plant, step)
        return max(mode_radii(lambda lam: agent_mode_matrix(
            plant, ss, sigma=sigma, eigenvalue=lam, step=step, delay=delay_steps,
            agent_zoh=zoh, controller_zoh=(Ad, Bd)), eigenvalues, lambda lam: agent_mode_matrices(
            plant, ss, sigma=sigma, eigenvalues=lam, step=step, delay=delay_steps,
            agent_zoh=zoh, controller_zoh=(Ad, Bd))).tolist())
    return max(mode_radii(lambda lam: _delayed_mode_matrix(ss, sigma, lam, step, Ad, Bd, delay_steps),
                          eigenvalues,
                          lambda lam: sampled_mode_matrices(ss, sigma, lam, step, Ad, Bd, delay_steps)).tolist())


def largest_stable_delay(controller: TransferFunction | StateSpace, *, sigma: float,
                         eigenvalues: NDArray[Any], step: float,
                         max_delay: int = 1000, agent: Agent = None) -> int | None:
    """The largest latency [communication steps] for which the sampled loop is stable,
    counting up from 0 to the first unstable delay; -1 when even no delay is unstable,
    None when every delay up to ``max_delay`` is stable.  ``agent``: the module docstring."""
    for delay in range(max_delay + 1):
        if delayed_spectral_radius(controller, sigma=sigma, eigenvalues=eigenvalues,
                                   step=step, delay_steps=delay, agent=agent) >= 1.0:
            return delay - 1
    return None


def largest_stable_step(controller: TransferFunction | StateSpace, *, sigma: float,
                        eigenvalues: NDArray[Any], step_min: float = 1e-5,
                        step_max: float = 10.0, n_scan: int = 241,
                        rtol: float = 1e-6, agent: Agent = None) -> float | None:
    """Largest communication step [s] below which the sampled loop is stable.

    Scans ``n_scan`` log-spaced steps in ``[step_min, step_max]`` for the *first* step
    with spectral radius >= 1, then bisects between it and the previous (stable) scan
    point to relative tolerance ``rtol``.  Returns ``None`` when every scanned step is
    stable, ``0.0`` when even ``step_min`` is unstable.  Stability windows beyond the
    first crossing are ignored on purpose: steps above the returned value are unsafe.
    ``agent``: see the module docstring.
    """
    positive("step_min", step_min)
    if not step_max > step_min or n_scan < 2:
        raise CertificateError(f"need 'step_max' > 'step_min' and 'n_scan' >= 2 (got "
                               f"{step_max}, {step_min}, {n_scan})")
    steps = np.logspace(np.log10(step_min), np.log10(step_max), n_scan)
    ss = siso_state_space(controller)

    def radius(h: float) -> float:
        return sampled_spectral_radius(ss, sigma=sigma, eigenvalues=eigenvalues, step=h,
                                       agent=agent)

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
    positive("sigma_min", sigma_min)
    sigmas = np.logspace(np.log10(sigma_min), np.log10(sigma_max), n)
    worst = [max(float(np.max(closed_loop_roots(controller, sigma=float(s),
                                                 eigenvalue=lam).real))
                 for lam in eigenvalues) for s in sigmas]
    unstable = tuple(float(s) for s, w in zip(sigmas, worst) if w >= 0)
    return SigmaSweep(tuple(float(s) for s in sigmas), tuple(worst), not unstable, unstable)
