"""docs/benchmarks.md is written by the benchmark commands: one section per command, replaced in place."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from hil.bench import publish


def test_a_section_is_replaced_and_the_others_kept_in_the_listed_order(tmp_path: Path) -> None:
    doc = tmp_path / "benchmarks.md"
    publish.publish("chart", "python -m hil.bench.chart", "tick 1.0 us\n", doc)
    publish.publish("missions", "python -m hil.bench.missions --seeds 1", "run A\n", doc)
    publish.publish("missions", "python -m hil.bench.missions --seeds 2", "run B\n", doc)
    text = doc.read_text()
    assert text.startswith(publish.HEADER)
    assert "run B" in text and "run A" not in text and "tick 1.0 us" in text
    assert text.index("<!-- section: missions -->") < text.index("<!-- section: chart -->")
    assert text.count("<!-- section: missions -->") == 1
    assert "- command: `python -m hil.bench.missions --seeds 2`" in text
    for line in ("- commit: ", "- interpreter: Python ", "- date: ", "- machine: "):
        assert line in text


def test_a_section_of_an_unknown_name_goes_after_the_known_ones() -> None:
    text = publish.update_document("", "zz-new", publish.render_section("zz-new", "cmd", "x"))
    text = publish.update_document(text, "chart", publish.render_section("chart", "cmd", "y"))
    assert text.index("section: chart") < text.index("section: zz-new")


def _bench(argv: list[str] | None) -> int:
    print("result", " ".join(argv or []))
    return 0 if argv != ["--fail"] else 1


def test_run_published_writes_only_on_success_and_not_with_no_publish(tmp_path: Path, monkeypatch, capsys) -> None:
    doc = tmp_path / "benchmarks.md"
    monkeypatch.setattr(publish, "BENCHMARKS_MD", doc)
    monkeypatch.setattr(publish, "REPO_ROOT", tmp_path)
    assert publish.run_published("chart", _bench, ["--fail"]) == 1
    assert not doc.exists()
    assert publish.run_published("chart", _bench, ["--x", "--no-publish"]) == 0
    assert not doc.exists()
    assert capsys.readouterr().out == "result --fail\nresult --x\n"  # the output still reaches the terminal
    assert publish.run_published("chart", _bench, ["--x", "--section", "chart-2"]) == 0
    text = doc.read_text()
    assert "<!-- section: chart-2 -->" in text and "result --x" in text
    assert "`python -m hil.bench.chart --x --section chart-2`" in text
    assert sys.stdout is not None and not isinstance(sys.stdout, publish._Tee)


def test_fences_in_the_output_cannot_end_the_code_block() -> None:
    section = publish.render_section("chart", "cmd", "a\n```\nb")
    assert section.count("```") == 2


@pytest.mark.parametrize("name", sorted(publish.SECTIONS))
def test_every_listed_section_names_a_benchmark_module(name: str) -> None:
    base = name.split("-")[0] if name.endswith(("-link", "-unfiltered", "-polyline", "-ss4")) else name
    module = Path(publish.__file__).with_name(base.replace("-", "_") + ".py")
    assert module.exists(), module


def _argparse_bench(argv: list[str] | None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil.bench.chart")
    ap.add_argument("--ticks", type=int, default=1)
    ap.parse_args(argv)
    print("ran")
    return 0


@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_lists_the_benchmark_options_then_section_and_no_publish_and_writes_nothing(
    flag: str, tmp_path: Path, monkeypatch, capsys
) -> None:
    doc = tmp_path / "benchmarks.md"
    monkeypatch.setattr(publish, "BENCHMARKS_MD", doc)
    assert publish.run_published("chart", _argparse_bench, [flag]) == 0
    out = capsys.readouterr().out
    assert "--ticks" in out and "ran" not in out
    assert out.index("--ticks") < out.index("--section NAME") < out.index("--no-publish")
    assert "(default: chart)" in out
    assert not doc.exists()


def test_every_published_benchmark_goes_through_run_published() -> None:
    """So that every one's --help shows --section and --no-publish (heading_errors only prints)."""
    for module in sorted(Path(publish.__file__).parent.glob("*.py")):
        if module.stem in ("__init__", "publish", "heading_errors"):
            continue
        assert "run_published(" in module.read_text(encoding="utf-8"), module.name
