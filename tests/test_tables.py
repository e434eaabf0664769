"""The docs' figure tables are what ``swarmcap.bench.tables`` makes of the committed results,
and the docs' links lead somewhere.

A table edited by hand, or a result file rerun without regenerating the docs
(``python -m swarmcap.bench.tables``), fails here.
"""
import json
import re
from pathlib import Path

import pytest

from swarmcap.bench import tables

ROOT = Path(__file__).resolve().parents[1]
DOCS = tables.documents(ROOT)
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def test_the_documents_exist_and_hold_tables():
    names = {p.relative_to(ROOT).as_posix() for p in DOCS}
    assert "README.md" in names and "docs/benchmarks.md" in names, names
    used = {m.group(2) for p in DOCS for m in tables.BLOCK.finditer(p.read_text())}
    assert "headline" in used and "accuracy" in used, used
    assert used <= set(tables.TABLES), used - set(tables.TABLES)


@pytest.mark.parametrize("path", DOCS, ids=[p.relative_to(ROOT).as_posix() for p in DOCS])
def test_the_committed_tables_match_the_committed_results(path):
    text = path.read_text()
    assert tables.render(text, path, tables.Results(ROOT / "bench" / "results"), ROOT) == text, (
        f"{path.relative_to(ROOT)}: a figure table differs from bench/results; run python -m swarmcap.bench.tables")


def test_a_changed_result_makes_the_docs_stale(tmp_path):
    """The check can fail: the same docs against a result file with one figure changed."""
    results = tmp_path / "results"
    for src in (ROOT / "bench" / "results").rglob("*.json"):
        dst = results / src.relative_to(ROOT / "bench" / "results")
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(src.read_bytes())
    data = json.loads((results / "accuracy.json").read_text())
    data["rows"][0]["mean_mm"] += 1.0
    (results / "accuracy.json").write_text(json.dumps(data))
    assert (ROOT / "docs" / "benchmarks.md") in tables.stale(ROOT, results)


def test_every_table_names_its_file_commit_and_cpu():
    results = tables.Results(ROOT / "bench" / "results")
    for name, make in tables.TABLES.items():
        text = make(results, "")
        assert "bench/results/" in text, name
        assert "commit" in text, name
        if name != "cpu":
            assert "CPU" in text, name


def test_chosen_on_a_take_comes_from_the_json_when_it_has_it():
    data = {"rows": [{"take": "cmu49_straight", "chosen": []}, {"take": "cmu_straight", "chosen": ["edge band"]}]}
    assert tables.chosen_on("cmu49_straight", data) == "nothing (held out)"
    assert tables.chosen_on("cmu_straight", data) == "edge band"
    meta = {"rows": [], "metadata": {"takes": {"opensim_straight": {"chosen": ["arm radii", "Sigma_0"]}}}}
    assert tables.chosen_on("opensim_straight", meta) == "arm radii, Sigma_0"


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation but hyphens dropped, spaces to hyphens."""
    out = set()
    for line in FENCE.sub("", path.read_text()).splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out


@pytest.mark.parametrize("path", DOCS, ids=[p.relative_to(ROOT).as_posix() for p in DOCS])
def test_every_link_resolves(path):
    broken = []
    for target in LINK.findall(FENCE.sub("", path.read_text())):
        if re.match(r"[a-z]+://|mailto:", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            broken.append(target)
        elif anchor and (dest.suffix != ".md" or anchor not in _anchors(dest)):
            broken.append(target)
    assert not broken, f"{path.relative_to(ROOT)}: links that lead nowhere: {broken}"


def test_the_readme_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    first = re.search(r"^```[a-z]*\n(.*?)^```", text, re.S | re.M).group(1)
    assert first.split("\n")[:2] == ["python3 dev.py demo", "python3 dev.py test"], first
    assert len(text.splitlines()) <= 220
