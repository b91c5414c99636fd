"""What every benchmark section shares: configuration, tables, plots, timing, statistics."""

from __future__ import annotations

import math
import os
import platform
import time
from dataclasses import dataclass, field

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Config:
    quick: bool = False
    out_dir: str = os.path.join(REPO, "docs")  # benchmarks.md goes here
    plot_dir: str = os.path.join(REPO, "docs", "bench")  # PNGs and per-section fragments
    command: str = "make bench"

    def n(self, full: int, quick: int) -> int:
        """A trial count: `full` normally, `quick` with --quick."""
        return quick if self.quick else full


class Skipped(Exception):
    """A section that cannot measure here (its data is missing): its committed results stay as they are."""


@dataclass
class Report:
    """One section's output: Markdown blocks (tables, text, plots) in order."""

    key: str
    title: str
    blocks: list[str] = field(default_factory=list)
    seconds: float = 0.0
    points: list[str] = field(default_factory=list)  # one-line findings for the summary at the top

    def point(self, s: str) -> None:
        self.points.append(s)
        print("*", s, flush=True)

    def text(self, s: str) -> None:
        self.blocks.append(s.strip("\n"))
        print(s.strip("\n"), "\n", flush=True)

    def table(self, headers, rows, caption: str | None = None) -> str:
        md = markdown_table(headers, rows)
        if caption:
            md = f"**{caption}**\n\n{md}"
        self.blocks.append(md)
        print(md, "\n", flush=True)
        return md

    def plot(self, path: str, alt: str, rel_to: str) -> None:
        rel = os.path.relpath(path, rel_to).replace(os.sep, "/")
        self.blocks.append(f"![{alt}]({rel})")
        print(f"[plot] {path}\n", flush=True)

    def markdown(self) -> str:
        return f"## {self.title}\n\n" + "\n\n".join(self.blocks) + "\n"


def fmt(v, digits: int = 3) -> str:
    """A table cell: numbers with `digits` significant figures, None as an en dash."""
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return "∞" if v > 0 else ("–∞" if v < 0 else "nan")
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 10 ** digits or a < 1e-3:
        return f"{v:.{digits - 1}e}"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
    return f"{v:.{decimals}f}"


def markdown_table(headers, rows) -> str:
    cells = [[fmt(c) for c in row] for row in rows]
    head = "| " + " | ".join(headers) + " |"
    sep = "|" + "|".join("---" for _ in headers) + "|"
    return "\n".join([head, sep] + ["| " + " | ".join(r) + " |" for r in cells])


def pct(x) -> float | None:
    return None if x is None else 100.0 * x


# --------------------------------------------------------------------------- statistics


def rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def median(a) -> float:
    a = np.asarray(a, float)
    return float(np.median(a)) if a.size else float("nan")


def rms_ratio_interval(n: int, k: float = 2.0) -> tuple[float, float]:
    """Where the RMS of n standard normals falls with ~k-sigma confidence: sqrt(chi2_n / n) ~ 1 +- k / sqrt(2n)."""
    s = 1.0 / math.sqrt(2.0 * n)
    return max(0.0, 1.0 - k * s), 1.0 + k * s


def growth_exponent(n, t) -> float:
    """Slope of log t against log n (least squares)."""
    x, y = np.log(np.asarray(n, float)), np.log(np.asarray(t, float))
    return float(np.polyfit(x, y, 1)[0])


# --------------------------------------------------------------------------- timing


def timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (
        f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}; "
        f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min)"
    )


def pyplot():
    """matplotlib's pyplot with the file-only Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 100, "font.size": 9})
    return plt


def savefig(fig, cfg: Config, name: str) -> str:
    os.makedirs(cfg.plot_dir, exist_ok=True)
    path = os.path.join(cfg.plot_dir, name)
    fig.savefig(path, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
