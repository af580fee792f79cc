"""benchmarks/registry.py lists every benchmark script, docs/benchmarks.md shows the table it
generates, and every results file belongs to a listed benchmark (or a listed `dexemg` command's
artefact) under a name the scheme `<name>[.<variant>].<suffix>` allows."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks import common, registry  # noqa: E402

SCRIPTS = {p.relative_to(common.BENCHMARKS).as_posix()
           for p in common.BENCHMARKS.rglob("*.py") if "results" not in p.parts}


def _helpers() -> set[str]:
    return set(registry.HELPERS)


def test_every_script_in_benchmarks_is_registered_or_a_helper() -> None:
    listed = {b.script for b in registry.BENCHMARKS}
    assert SCRIPTS - _helpers() == listed, (sorted(SCRIPTS - _helpers() - listed),
                                           sorted(listed - SCRIPTS))
    assert len({b.name for b in registry.BENCHMARKS}) == len(registry.BENCHMARKS)


def test_every_benchmark_takes_quick_and_variant_through_common() -> None:
    for b in registry.BENCHMARKS:
        text = b.path.read_text()
        assert "common.parser(" in text and "common.parse(" in text, b.script
        # write_report is write_results with the Markdown table beside it
        assert "common.write_results(" in text or "common.write_report(" in text, b.script


def test_scripts_and_results_are_in_area_folders() -> None:
    for b in registry.BENCHMARKS:
        assert b.area in registry.AREAS, b.script
    assert {p.name for p in common.BENCHMARKS.iterdir() if p.is_dir()} - {"__pycache__"} == \
        {*registry.AREAS, "results"}
    assert {p.name for p in common.RESULTS.iterdir()} == set(registry.AREAS)


def test_the_docs_table_is_the_generated_one() -> None:
    text = registry.DOCS.read_text()
    assert registry.docs_with_table(text) == text, \
        "docs/benchmarks.md is stale: run benchmarks/registry.py --update-docs"
    assert registry.markdown() in text


def test_every_registered_result_exists() -> None:
    for b in registry.BENCHMARKS:
        names = {p.name.split(".")[0] for p in b.results_dir.glob("*.*")}
        missing = set(b.results) - names
        assert not missing, (b.script, missing)


def test_every_results_file_belongs_to_a_benchmark_and_a_listed_variant() -> None:
    owners = {r: b for b in registry.BENCHMARKS for r in b.results}
    for path in sorted(p for p in common.RESULTS.rglob("*") if p.is_file()):
        rel = path.relative_to(common.RESULTS)
        if rel.as_posix() in registry.ARTEFACTS:
            continue
        stem, *variant_and_suffix = path.name.split(".")
        assert stem in owners, f"{rel}: no benchmark writes it"
        b = owners[stem]
        assert path.parent == b.results_dir, f"{rel}: not in {b.script}'s results folder"
        variant = ".".join(variant_and_suffix[:-1])
        assert variant in {"", "quick"} | {v for v, _ in b.variants}, \
            f"{rel}: variant {variant!r} is not listed for {b.script}"


def test_costs_say_how_they_were_found() -> None:
    for b in registry.BENCHMARKS:
        for cost in (b.quick, b.full):
            assert cost.seconds > 0
            assert cost.text().endswith(("(measured)", "(estimated)"))


def test_a_quick_run_passes_quick_to_every_command_and_a_full_run_does_not() -> None:
    for b in registry.BENCHMARKS:
        quick, full = registry.commands(b, quick=True), registry.commands(b, quick=False)
        assert quick and all("--quick" in c for c in quick), b.script
        assert full and not any("--quick" in c for c in full), b.script
        assert all(Path(c[1]) == b.path for c in quick + full)


def test_a_benchmark_whose_input_is_missing_is_skipped_not_run(monkeypatch, capsys) -> None:
    lonely = registry.Benchmark(
        "cli/config_load.py", "a benchmark that needs a run folder", registry.Cost(1, True),
        registry.Cost(1, True), ("config_load",), requires=("runs/no-such-run/best.pt",))
    monkeypatch.setattr(registry, "BENCHMARKS", (lonely,))
    ran = []
    monkeypatch.setattr(registry.subprocess, "run", lambda *a, **k: ran.append(a))
    assert registry.run("quick", None) == 0
    assert not ran
    assert "skipped, needs runs/no-such-run/best.pt" in capsys.readouterr().out
