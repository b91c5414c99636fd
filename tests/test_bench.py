"""The benchmark runner leaves committed results alone where it cannot measure."""

from __future__ import annotations

import importlib

from bench import datasets, real_photos

bench_main = importlib.import_module("bench.__main__")

COMMITTED = "## 4. Real photos\n\nmeasured on a machine that had the data\n"


def test_a_section_without_its_data_keeps_the_committed_page(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(datasets, "available", lambda name: (False, f"dataset {name!r} not found"))
    frag = tmp_path / "bench" / "real.md"
    frag.parent.mkdir()
    frag.write_text(COMMITTED, encoding="utf-8")
    (tmp_path / "bench" / "real.points.md").write_text("- a committed finding\n", encoding="utf-8")
    assert bench_main.main(["--section", "real", "--out", str(tmp_path)]) == 0
    assert frag.read_text(encoding="utf-8") == COMMITTED
    assert (tmp_path / "bench" / "real.points.md").read_text(encoding="utf-8") == "- a committed finding\n"
    page = (tmp_path / "benchmarks.md").read_text(encoding="utf-8")
    assert COMMITTED.strip() in page and "skipped" not in page
    assert "not measured here" in capsys.readouterr().out
    assert real_photos.ds is datasets  # the section asks the module patched above


def test_a_sections_hand_written_notes_follow_its_generated_fragment(tmp_path):
    """docs/bench/KEY.notes.md (written by hand; a run rewrites KEY.md only) is appended after section KEY."""
    from bench.__main__ import SECTIONS, assemble
    from bench.common import Config

    key = next(iter(SECTIONS))
    (tmp_path / f"{key}.md").write_text("## generated\n\nthe table\n")
    (tmp_path / f"{key}.notes.md").write_text("a profile, by hand\n")
    text = open(assemble(Config(out_dir=str(tmp_path), plot_dir=str(tmp_path))), encoding="utf-8").read()
    assert text.index("the table") < text.index("a profile, by hand")
    assert text.count("a profile, by hand") == 1
