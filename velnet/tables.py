"""Table and figure writers the reports share: markdown tables, CSVs and PNGs, byte-identical between runs."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.files import atomic_write_bytes, atomic_write_text, csv_text


def fmt_cell(v) -> str:
    """Table cell text: 3 decimals for floats, an en dash for missing values."""
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return f"{v:.3f}"
    return str(v)


def interval_cell(v: float, lo: float, hi: float) -> str:
    """'v (lo-hi)' with 2 decimals; 'v' alone without an interval; an en dash without a value."""
    if not np.isfinite(v):
        return "–"
    return f"{v:.2f} ({lo:.2f}-{hi:.2f})" if np.isfinite(lo) else f"{v:.2f}"


def md_table(df: pd.DataFrame) -> str:
    """A GitHub markdown table of a DataFrame."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(fmt_cell(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def write_csv(path: Path, df: pd.DataFrame) -> None:
    """Write a CSV atomically with fixed float formatting and formula-safe text cells."""
    atomic_write_text(path, csv_text(df))


def pyplot():
    """matplotlib.pyplot with the non-interactive backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def savefig(fig, path: Path) -> None:
    """Save a matplotlib figure as PNG atomically, without metadata that changes between runs."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
