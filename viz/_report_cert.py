"""The certificate section: ``niswarm check``'s figures as HTML, from ``Certificate.to_dict()``.

Every number shown carries ``data-cert="<path>"`` (its place in the ``niswarm check --json``
dictionary, e.g. ``sampled.spectral_radius`` or ``groups.0.modes.1.roots.2.re``), written
with 6 significant digits; the whole dictionary is embedded as JSON too.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._plots import loci_frequencies
from ._report_figs import SvgFigure, figure_imag_n, svg_figure

__all__ = ["certificate_html", "json_for_script", "polynomial_text"]

Cert = Mapping[str, Any]


def json_for_script(obj: Any) -> str:
    """JSON safe inside a ``<script>`` element (no ``<``, ``>``, ``&``)."""
    return (json.dumps(obj, allow_nan=False).replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("&", "\\u0026"))


def _get(d: Cert, path: str) -> Any:
    node: Any = d
    for part in path.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def _num(d: Cert, path: str) -> str:
    value = _get(d, path)
    if value is None:
        return f'<span class="num" data-cert="{path}" data-null="1">—</span>'
    return f'<span class="num" data-cert="{path}">{float(value):.6g}</span>'


def _complex(d: Cert, path: str) -> str:
    im = float(_get(d, f"{path}.im"))
    if im == 0.0:
        return _num(d, f"{path}.re")
    sign = "+" if im >= 0 else "−"
    return (f'{_num(d, f"{path}.re")} {sign} <span class="num" data-cert="{path}.im" data-abs="1">'
            f"{abs(im):.6g}</span>j")


def _mark(ok: bool) -> str:
    return '<span class="ok">✓</span>' if ok else '<span class="bad">✗</span>'


def polynomial_text(coeffs: Sequence[float]) -> str:
    """``[-1, -1]`` → ``−s − 1``; highest power first."""
    c = [float(v) for v in coeffs]
    while len(c) > 1 and c[0] == 0.0:
        c = c[1:]
    terms = []
    for k, v in enumerate(c):
        power = len(c) - 1 - k
        if v == 0.0 and len(c) > 1:
            continue
        mag = abs(v)
        var = "" if power == 0 else ("s" if power == 1 else f"s{_superscript(power)}")
        body = f"{mag:g}" if (mag != 1.0 or not var) else ""
        sign = "−" if v < 0 else "+"
        terms.append((sign, body + var))
    if not terms:
        return "0"
    first_sign, first = terms[0]
    text = ("−" if first_sign == "−" else "") + first
    for sign, body in terms[1:]:
        text += f" {sign} {body}"
    return text


def _superscript(n: int) -> str:
    return str(n).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))


def _sni(d: Cert, num: Sequence[float] | None, den: Sequence[float] | None) -> tuple[str, SvgFigure | None]:
    sni = d["sni"]
    n_text = (f"N(s) = ({html.escape(polynomial_text(num))}) / ({html.escape(polynomial_text(den))})"
              if num is not None and den is not None else f"N(s) = {html.escape(str(d['controller']))}")
    poles = ", ".join(_complex(d, f"sni.poles.{k}") for k in range(len(sni["poles"]))) or "none"
    fails = "".join(f'<li class="bad">{html.escape(f["message"])}</li>' for f in sni["failures"])
    body = (f'<p class="formula" id="n-of-s">{n_text}, σ = {_num(d, "sigma")}</p>'
            f'<ul><li>{_mark(sni["ok"])} N(s) strictly negative imaginary: poles {poles} (all in Re s &lt; 0), '
            f"Im N(jω) &lt; 0 for every ω &gt; 0</li>"
            f'<li>{_mark(d["dc_gain_negative"])} N(0) = {_num(d, "dc_gain")} &lt; 0; '
            f'N(∞) = {_num(d, "high_frequency_gain")}</li>{fails}</ul>')
    figure = None
    if num is not None and den is not None:
        bands = [(f["band"][0], f["band"][1]) if f.get("band") else (f["omega"], f["omega"])
                 for f in sni["failures"] if f.get("omega") is not None or f.get("band")]
        figure = svg_figure(figure_imag_n(num=list(num), den=list(den), omega=loci_frequencies(), bands=bands))
    return body, figure


def _assumptions(d: Cert) -> str:
    rows = "".join(
        f'<tr><td>{r["assumption"]}</td><td>{html.escape(r["subject"])}</td><td>{_mark(r["ok"])}</td>'
        f'<td>{html.escape(r["message"])}</td>'
        f'<td>{"" if r["value"] is None else _num(d, f"assumptions.results.{k}.value")}</td></tr>'
        for k, r in enumerate(d["assumptions"]["results"]))
    return ('<h3>Assumptions 1–3</h3><table class="data"><thead><tr><th>#</th><th>subject</th><th></th>'
            f"<th>finding</th><th>value</th></tr></thead><tbody>{rows}</tbody></table>")


def _eta(d: Cert, targets: Sequence[str]) -> str:
    out = ['<h3>Formation weights η = −L<sub>f</sub><sup>−1</sup> L<sub>τ</sub> per group (Lemma 3)</h3>']
    head = "".join(f"<th>{html.escape(t)}</th>" for t in targets)
    for g, f in enumerate(d["formation"]):
        flag = ""
        if not f["rows_agree"]:
            flag = ('<p class="flag bad">⚠ pinning is not rank one: the agents of this group track different '
                    "mixtures of the targets, so the group has no common formation centre and Lemma 3's closed "
                    f'form 1gᵀ/Σg does not hold. {html.escape(f["message"])}</p>')
        elif not f["matches_closed_form"]:
            flag = f'<p class="flag warn">⚠ {html.escape(f["message"])}</p>'
        rows = "".join(
            f"<tr><td>{html.escape(agent)}</td>" + "".join(
                f"<td>{_num(d, f'formation.{g}.eta.{i}.{k}')}</td>" for k in range(len(targets))) + "</tr>"
            for i, agent in enumerate(f["agents"]))
        closed = "".join(f"<td>{_num(d, f'formation.{g}.closed_form.{k}')}</td>" for k in range(len(targets)))
        out.append(f'<div class="eta" '
                   f'data-group="{html.escape(f["group"])}"><h4>{_mark(f["rows_agree"] and f["matches_closed_form"])} '
                   f'group {html.escape(f["group"])}</h4>{flag}<table class="data"><thead><tr><th>agent</th>{head}</tr>'
                   f'</thead><tbody>{rows}<tr class="closed"><td>g/Σg</td>{closed}</tr></tbody></table></div>')
    return "".join(out)


def _poles(d: Cert) -> str:
    out = ["<h3>Closed-loop poles per eigenvalue λ of L<sub>ii</sub>: roots of s² den(s) − σλ num(s)</h3>"]
    step = _num(d, "sampled.step")
    for g, group in enumerate(d["groups"]):
        rows = []
        for k, mode in enumerate(group["modes"]):
            p = f"groups.{g}.modes.{k}"
            roots = ", ".join(_complex(d, f"{p}.roots.{r}") for r in range(len(mode["roots"])))
            rows.append(f"<tr><td>{_complex(d, f'{p}.eigenvalue')}</td><td>{roots}</td>"
                        f"<td>{_complex(d, f'{p}.slowest')}</td><td>{_mark(mode['stable'])}</td>"
                        f"<td>{_num(d, f'{p}.spectral_radius')}</td></tr>")
        out.append(f'<h4>{_mark(group["stable"])} group {html.escape(group["group"])}</h4><table class="data">'
                   f"<thead><tr><th>λ</th><th>closed-loop poles</th><th>slowest</th><th>Re &lt; 0</th>"
                   f"<th>spectral radius at h = {step} s</th></tr></thead><tbody>{''.join(rows)}</tbody></table>")
    sp = d["slowest_pole"]
    out.append(f'<p>Slowest pole overall: {_complex(d, "slowest_pole.pole")} (group {html.escape(sp["group"])}, '
               f'λ = {_complex(d, "slowest_pole.eigenvalue")}); time constant '
               f"{_time_constant(sp['pole']['re'])}.</p>")
    return "".join(out)


def _time_constant(re: float) -> str:
    return f"{-1.0 / re:.3g} s" if re < 0 and math.isfinite(re) else "—"


def _sampled(d: Cert) -> str:
    s = d["sampled"]
    bound = "none found up to 10 s" if s["max_stable_step"] is None else f'{_num(d, "sampled.max_stable_step")} s'
    return (f'<h3>Sampled data</h3><p>{_mark(s["stable"])} At the run\'s communication step h = '
            f'{_num(d, "sampled.step")} s the sampled-data loop\'s spectral radius is '
            f'{_num(d, "sampled.spectral_radius")} ({"&lt;" if s["stable"] else "≥"} 1); the largest stable step is '
            f"{bound}.</p>")


def certificate_html(d: Cert, *, targets: Sequence[str], num: Sequence[float] | None,
                     den: Sequence[float] | None) -> tuple[str, list[SvgFigure]]:
    """The certificate section's body and its figures (Im N(jω)).

    Args:
        d: ``Certificate.to_dict()`` (what ``niswarm check --json`` prints).
        targets: target names in scenario order (η's columns).
        num, den: N(s)'s coefficients, highest power first (None: not written out, no plot).
    """
    verdict = ('<p class="verdict ok">✓ all conditions of Theorem 2 hold</p>' if d["ok"] else
               '<p class="verdict bad">✗ FAILED: ' + "; ".join(html.escape(p) for p in d["problems"]) + "</p>")
    sni, figure = _sni(d, num, den)
    notes = "".join(f'<li>{html.escape(n)}</li>' for n in d["notes"])
    parts = [verdict, "<h3>Controller</h3>", sni]
    if figure is not None:
        parts.append(f'<figure class="fig" id="fig-imag-n">{figure.svg}<figcaption>Im N(jω), ω log-spaced in '
                     "[10⁻², 10³] rad/s; a failing band would be shaded red.</figcaption></figure>")
    parts += [_assumptions(d), _eta(d, targets), _poles(d), _sampled(d)]
    if notes:
        parts.append(f"<h3>Notes</h3><ul>{notes}</ul>")
    parts.append(f'<script type="application/json" id="certificate-json">{json_for_script(_finite(d))}</script>')
    return "".join(parts), [figure] if figure is not None else []


def _finite(obj: Any) -> Any:
    """``obj`` with non-finite floats as strings (JSON has none)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
