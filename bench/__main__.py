"""Run Trapeze's benchmarks and write docs/benchmarks.md.

    .venv/bin/python -m bench                      # everything (make bench), about 15 minutes
    .venv/bin/python -m bench --section efficiency # one section (repeatable: --section a --section b)
    .venv/bin/python -m bench --quick              # small trial counts, written to out/bench-quick/
    .venv/bin/python -m bench --list

Sections: paper (the paper's simulation), efficiency (against the
Cramér-Rao bound), peers (fSpy, OpenCV, the paper's linear method), real
(real photos against reference calibrations), speed (speed and scaling),
honesty (whether the reported standard deviations match the errors), doubt
(hard input: valid marks solved, doubtful answers flagged, impossible ones refused),
snapping (sub-pixel snapping of marks to the photos' corners),
detected_snap (a hand line drawn over a detected one: why it keeps it),
fspy (parity with fSpy's stored cameras, and where Trapeze goes further),
points (points and faces: exact, honest std, heights from one photo),
lens (lens distortion estimated: focal, k1, k2 against the Cramér-Rao bound),
detect (automatic lines: York from its pixels, our detector beside OpenCV's LSD).
Each section writes its Markdown to ``<out>/bench/<section>.md`` and its
plots beside it; ``<out>/benchmarks.md`` is then assembled from every
section's latest fragment, so running one section refreshes only its part.
No benchmark asserts anything about time; the accuracy claims are pinned by
tests/test_statistics.py and tests/test_real_data.py.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

if __package__ in (None, ""):  # run as a script (python bench/__main__.py): make `bench` importable from the repository root
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "bench"

from . import detect, detected_snap, doubt, efficiency, fspy_parity, honesty, lens, paper_sim, peers, points, real_photos, snapping, speed  # noqa: E402
from .common import REPO, Config, Skipped, machine  # noqa: E402

SECTIONS = {
    "paper": paper_sim,
    "efficiency": efficiency,
    "peers": peers,
    "real": real_photos,
    "speed": speed,
    "honesty": honesty,
    "doubt": doubt,
    "snapping": snapping,
    "detected_snap": detected_snap,
    "fspy": fspy_parity,
    "points": points,
    "lens": lens,
    "detect": detect,
}

INTRO = """# Benchmarks

How right and how fast Trapeze is: against the paper's own experiment, against
the physical limit (the Cramér-Rao bound), against the tools a user would use
instead, against photos someone else calibrated, and as projects grow. Every
number below was measured by the command shown with each section; nothing here
is typed by hand. Regenerate with `make bench` (all sections) or
`.venv/bin/python -m bench --section NAME` (one section; this page is then
reassembled from every section's latest run).

**Cramér-Rao bound.** For Gaussian marking noise σ the bound of the solver's
model is σ² (JᵀJ)⁻¹ with J the Jacobian of the reprojections at the *true*
parameters. Solving the noise-free project with `core.solve(..., sigma_px=σ)`
lands exactly on the truth and reports the square roots of that matrix's
diagonal (propagated to fu, u0, v0 and the box lengths): that report is the
bound used here (`bench/scenes.py`).

Pixel convention: the project file's (centre of the top-left pixel at
(0.5, 0.5)); OpenCV's and VGG's coordinates are shifted by +0.5 px before any
comparison.
"""


def assemble(cfg: Config) -> str:
    frag_dir = cfg.plot_dir
    parts = [INTRO]
    points = []
    for key in SECTIONS:
        path = os.path.join(frag_dir, f"{key}.points.md")
        if os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                points.append(f.read().rstrip("\n"))
    if points:
        parts.append("## Summary\n\n" + "\n".join(p for p in points if p) + "\n")
    summary = os.path.join(frag_dir, "summary.md")
    if os.path.exists(summary):
        with open(summary, encoding="utf-8") as f:
            parts.append(f.read())
    for key in SECTIONS:
        path = os.path.join(frag_dir, f"{key}.md")
        if os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                parts.append(f.read())
        else:
            parts.append(f"## {key}\n\nNot run yet: `.venv/bin/python -m bench --section {key}`.\n")
        # Hand-written notes on a section (profiles, what was tried and not taken) live beside its fragment:
        # a run rewrites {key}.md, never {key}.notes.md.
        notes = os.path.join(frag_dir, f"{key}.notes.md")
        if os.path.exists(notes):
            with open(notes, encoding="utf-8") as f:
                parts.append(f.read())
    text = "\n".join(parts)
    os.makedirs(cfg.out_dir, exist_ok=True)
    path = os.path.join(cfg.out_dir, "benchmarks.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("--section", action="append", choices=list(SECTIONS), help="run only this section (repeatable)")
    ap.add_argument("--quick", action="store_true", help="small trial counts (a smoke run); writes to out/bench-quick")
    ap.add_argument("--out", help="folder for benchmarks.md (default docs/, or out/bench-quick/ with --quick)")
    ap.add_argument("--list", action="store_true", help="list the sections and exit")
    args = ap.parse_args(argv)
    if args.list:
        for k, mod in SECTIONS.items():
            print(f"{k:12s} {mod.__doc__.splitlines()[0]}")
        return 0
    out = os.path.abspath(args.out or (os.path.join(REPO, "out", "bench-quick") if args.quick else os.path.join(REPO, "docs")))
    cmd = "make bench" if not (args.section or args.quick or args.out) else (
        ".venv/bin/python -m bench" + "".join(f" --section {s}" for s in (args.section or []))
        + (" --quick" if args.quick else "") + (f" --out {args.out}" if args.out else "")
    )
    cfg = Config(quick=args.quick, out_dir=out, plot_dir=os.path.join(out, "bench"), command=cmd)
    os.makedirs(cfg.plot_dir, exist_ok=True)
    t_all = time.perf_counter()
    skipped = []
    for key in args.section or list(SECTIONS):
        print(f"\n===== {key} =====\n", flush=True)
        t = time.perf_counter()
        try:
            rep = SECTIONS[key].run(cfg)
        except Skipped as e:
            print(f"[{key}: not measured here ({e}); its committed results are left as they were]", flush=True)
            skipped.append(key)
            continue
        rep.seconds = time.perf_counter() - t
        stamp = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
        footer = (
            f"\n*Produced by `{cmd}` ({'quick mode, ' if cfg.quick else ''}this section {rep.seconds:.0f} s, "
            f"{stamp}; {machine()}).*\n"
        )
        with open(os.path.join(cfg.plot_dir, f"{key}.md"), "w", encoding="utf-8") as f:
            f.write(rep.markdown() + footer)
        with open(os.path.join(cfg.plot_dir, f"{key}.points.md"), "w", encoding="utf-8") as f:
            f.write("".join(f"- {p}\n" for p in rep.points))
        print(f"[{key}: {rep.seconds:.0f} s]", flush=True)
    total = time.perf_counter() - t_all
    if not args.section:
        with open(os.path.join(cfg.plot_dir, "summary.md"), "w", encoding="utf-8") as f:
            f.write(f"*Last full run: `{cmd}`, {total / 60:.1f} minutes in all"
                    f"{' (quick mode)' if cfg.quick else ''}"
                    f"{''.join(f'; {k} not measured in this run (its section is from an earlier one)' for k in skipped)}.*\n")
    path = assemble(cfg)
    print(f"\nwrote {path} ({total:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
