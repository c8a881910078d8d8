"""The LaTeX rendering of tables: text escaped to ASCII LaTeX (:func:`latex_text`), a DataFrame as a booktabs table
(:func:`latex_table`), and a :class:`~gcrl_hpo.analysis.tables.Table`'s LaTeX (:func:`table_latex`)."""

from __future__ import annotations

import re
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.tables import Table

__all__ = ["latex_table", "latex_text", "table_latex"]

_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}
_LATEX_MATH = {
    "ρ": r"\rho",
    "η": r"\eta",
    "α": r"\alpha",
    "ν": r"\nu",
    "σ": r"\sigma",
    "λ": r"\lambda",
    "μ": r"\mu",
    "±": r"\pm",
    "→": r"\to",
    "≥": r"\geq",
    "≤": r"\leq",
    "≈": r"\approx",
    "²": r"^2",
    "⁺": r"^+",
    "⁻": r"^-",
    "·": r"\cdot",
    "×": r"\times",
    "⌈": r"\lceil",
    "⌉": r"\rceil",
    "φ": r"\phi",
    "ε": r"\varepsilon",
    "Σ": r"\Sigma",
    "Δ": r"\Delta",
    "≠": r"\neq",
    "∈": r"\in",
    "′": r"'",
}
_TEXT = {"–": "--", "—": "---", "’": "'", "‘": "`", "“": "``", "”": "''", "…": "..."}
_SUBSCRIPTS = str.maketrans("₀₁₂₃₄₅₆₇₈₉", "0123456789")
_GREEK = "ρηανσλμ"
_PATTERNS: list[tuple[re.Pattern[str], Any]] = [
    (
        re.compile(r"R²_(\w+)"),
        lambda m: (
            rf"$R^2_{{\mathrm{{{m.group(1)}}}}}$"
            if m.group(1) not in _GREEK
            else rf"$R^2_{{{_LATEX_MATH[m.group(1)]}}}$"
        ),
    ),
    (re.compile(r"ρ(\d+(?:\.\d+)?)"), lambda m: rf"$\rho_{{{m.group(1)}}}$"),
    (re.compile(r"w_max"), lambda m: r"$w_{\max}$"),
    (re.compile(r"<0\.01"), lambda m: r"$<0.01$"),
    (re.compile(r"(\d+(?:\.\d+)?)%"), lambda m: rf"{m.group(1)}\%"),
    (re.compile("(\\w)\u0304"), lambda m: rf"$\bar{{{m.group(1)}}}$"),
    (re.compile("(\\w)\u0303"), lambda m: rf"$\tilde{{{m.group(1)}}}$"),
    (re.compile("[₀₁₂₃₄₅₆₇₈₉]+"), lambda m: f"$_{{{m.group(0).translate(_SUBSCRIPTS)}}}$"),
]


def _fallback(char: str) -> str:
    """An ASCII stand-in for a character the maps do not cover (its Unicode name, or ``?``)."""
    import unicodedata

    name = unicodedata.name(char, "")
    return f"[{name.lower()}]" if name else "?"


def latex_text(text: Any) -> str:
    """``text`` as ASCII LaTeX: special characters escaped, Greek letters and ±, →, ², ⌈, … in math mode,
    S̄ → $\\bar{S}$, subscript digits, and the tables' symbols (R²_η → $R^2_{\\eta}$, ρ0.9 → $\\rho_{0.9}$,
    w_max → $w_{\\max}$, – → --). Anything else non-ASCII becomes its bracketed Unicode name, so it compiles."""
    raw = "" if text is None else str(text)
    protected: list[str] = []

    def protect(value: str) -> str:
        protected.append(value)
        return f"\x00{len(protected) - 1}\x00"

    for pattern, replace in _PATTERNS:
        raw = pattern.sub(lambda m, r=replace: protect(r(m)), raw)
    out = []
    for char in raw:
        if char in _LATEX_SPECIAL:
            out.append(_LATEX_SPECIAL[char])
        elif char in _LATEX_MATH:
            out.append(f"${_LATEX_MATH[char]}$")
        elif char in _TEXT:
            out.append(_TEXT[char])
        elif char.isascii():
            out.append(char)
        else:
            out.append(_fallback(char))
    joined = "".join(out).replace("$$", "")
    return re.sub("\x00(\\d+)\x00", lambda m: protected[int(m.group(1))], joined)


def latex_table(
    display: pd.DataFrame, caption: str = "", label: str = "", resize: bool = True, raw_caption: bool = False
) -> str:
    """A booktabs ``table`` environment of ``display`` (``\\toprule``, a ``\\midrule`` between environments,
    ``\\bottomrule``); ``resize`` wraps wide tables in ``\\resizebox{\\textwidth}{!}{…}``. The caption is escaped
    with :func:`latex_text` unless ``raw_caption`` (it is LaTeX already)."""
    columns = [str(c) for c in display.columns]
    left = {"Environment", "Algorithm", "Landscape", "Close pair"}
    spec = "".join("l" if c in left else "r" for c in columns) or "l"
    lines = [r"\begin{table}[t]", r"\centering", r"\small"]
    wide = resize and len(columns) > 7
    if wide:
        lines.append(r"\resizebox{\textwidth}{!}{%")
    lines += [
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
        " & ".join(latex_text(c) for c in columns) + r" \\",
        r"\midrule",
    ]
    previous = None
    for _, row in display.iterrows():
        environment = row.get("Environment") if "Environment" in display.columns else None
        if previous is not None and environment is not None and environment != previous:
            lines.append(r"\midrule")
        previous = environment
        lines.append(" & ".join(latex_text(row[c]) for c in display.columns) + r" \\")
    if display.empty:
        lines.append(r"\multicolumn{" + str(max(1, len(columns))) + r"}{l}{(no rows)} \\")
    lines += [r"\bottomrule", r"\end{tabular}" + ("%" if wide else "")]
    if wide:
        lines.append("}")
    if caption:
        lines.append(rf"\caption{{{caption if raw_caption else latex_text(caption)}}}")
    if label:
        lines.append(rf"\label{{{label}}}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def table_latex(table: Table) -> str:
    caption = f"\\textbf{{{latex_text(table.title)}.}} {latex_text(table.caption)}"
    text = latex_table(table.display, caption=caption, label=f"tab:{table.key}", raw_caption=True)
    if table.summary_display is not None and not table.summary_display.empty:
        text += "\n" + latex_table(
            table.summary_display, caption=f"{table.title}: per-environment summary", label=f"tab:{table.key}_summary"
        )
    comments = [f"% input: {latex_text(line)}" for line in table.inputs]
    comments += [f"% missing: {latex_text(line)}" for line in table.missing]
    comments += [f"% note: {latex_text(line)}" for line in table.notes]
    return ("\n".join(comments) + "\n" if comments else "") + text
