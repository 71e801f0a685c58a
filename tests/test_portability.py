"""A clone stands on its own on any x86-64 machine: no test leans on float bits recorded on
another machine, and the docs point only inside the repository."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TENSOR_SUFFIXES = {".safetensors", ".pt", ".pth", ".npy", ".npz", ".ckpt"}
ORDINALS = ("first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|"
            "twelfth")


def test_no_test_reads_tensors_stored_on_another_machine():
    """Stored tensors hold one CPU's rounding; references are computed in the test run."""
    stored = [p.relative_to(ROOT) for p in (ROOT / "tests").rglob("*")
              if p.suffix in TENSOR_SUFFIXES]
    assert not stored, f"tensor files under tests/: {stored}"
    for test in (ROOT / "tests").rglob("*.py"):
        if test.name != Path(__file__).name:
            assert "only meaningful on" not in test.read_text(), test


def test_readme_names_no_path_outside_the_repository():
    text = (ROOT / "README.md").read_text()
    assert not re.findall(r"\.\./\w", text), "README.md points outside the clone"


def test_docs_give_dates_not_rounds_of_work():
    """Figures carry their date, command and machine; no heading names a round of work."""
    heading = re.compile(rf"^#+ .*\b({ORDINALS})\b", re.IGNORECASE | re.MULTILINE)
    round_of_work = re.compile(rf"\b({ORDINALS})\b.{{0,3}}(session|round)", re.IGNORECASE)
    for doc in [*(ROOT / "docs").rglob("*.md"), *(ROOT / "docs").rglob("*.txt"),
                *(ROOT / "cards").rglob("*.yaml"), ROOT / "README.md"]:
        text = doc.read_text()
        assert not heading.search(text), (doc, heading.search(text))
        assert not round_of_work.search(text), (doc, round_of_work.search(text))


def test_docs_and_code_cite_no_issue_numbers():
    """The docs, recipes, cards, code and comments speak of the project, not of the tracker
    a user of the repository never sees (CHANGELOG.md, the history, may)."""
    cited = re.compile(r"\bissues?[- ]#?\d+", re.IGNORECASE)
    files = [*(ROOT / "docs").rglob("*.md"), ROOT / "README.md", ROOT / "Makefile",
             *(ROOT / "recipes").rglob("*.yaml"), *(ROOT / "cards").rglob("*.yaml"),
             *[p for d in ("rc_offline", "tests", "benchmarks") for p in (ROOT / d).rglob("*.py")]]
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in files
             for m in cited.finditer(p.read_text())]
    assert not found, found


def test_method_lists_every_transfer_knob():
    """docs/METHOD.md's knob table names every TransferConfig field (a new knob is
    documented with its default where it is chosen)."""
    import dataclasses

    from rc_offline.transfer.config import TransferConfig

    text = (ROOT / "docs" / "METHOD.md").read_text()
    table = text.split("### `TransferConfig`", 1)[1].split("###", 1)[0]
    missing = [f.name for f in dataclasses.fields(TransferConfig) if f"`{f.name}`" not in table]
    assert not missing, f"docs/METHOD.md, TransferConfig table lacks {missing}"
