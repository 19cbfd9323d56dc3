"""The README and docs/ stay true: size, links, and the commands they show.

The commands are read from README.md's code blocks, so a test breaks when the README drifts
from the code: the ``gym.make`` snippet is executed, and every pipeline command the README
shows answers ``--help``.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_BYTES = 12_000
PIPELINE = ("scate-collect", "scate-train", "scate-eval", "scate-drive", "scate-bench")
"""The five commands of the README's pipeline: collect, train, eval, drive, bench."""

_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_WEB = re.compile(r"https?://", re.IGNORECASE)


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def _code_blocks(text: str, language: str) -> list[str]:
    """The bodies of the fenced code blocks of ``language`` in ``text``."""
    return [body for lang, body in _FENCE.findall(text) if lang == language]


def _without_code(text: str) -> str:
    """``text`` with its fenced code blocks removed (links are not looked for in code)."""
    return _FENCE.sub("", text)


def _links(text: str) -> list[str]:
    """Targets of the Markdown links of ``text`` outside code blocks."""
    return _LINK.findall(_without_code(text))


def test_link_and_block_parsers_find_what_they_should() -> None:
    text = (
        "See [a](docs/a.md) and [b](../b.md#part).\n"
        "```bash\nscate-bench --help\n```\n"
        "```python\nprint(1)\n```\n"
        "```text\n[not a link](x.md)\n```\n"
    )
    assert _links(text) == ["docs/a.md", "../b.md#part"]
    assert _code_blocks(text, "bash") == ["scate-bench --help\n"]
    assert _code_blocks(text, "python") == ["print(1)\n"]


def test_readme_is_at_most_12_kb() -> None:
    size = len(README.read_bytes())
    assert size <= MAX_README_BYTES, f"README.md is {size} bytes; at most {MAX_README_BYTES}"


def test_docs_exist_and_the_readme_links_every_page() -> None:
    pages = sorted(p.name for p in DOCS.glob("*.md"))
    assert "index.md" in pages
    linked = {Path(t.split("#", 1)[0]).name for t in _links(README.read_text(encoding="utf-8"))}
    index = {Path(t.split("#", 1)[0]).name for t in _links((DOCS / "index.md").read_text())}
    for page in pages:
        if page != "index.md":
            assert page in index, f"docs/index.md does not link docs/{page}"
    assert "index.md" in linked, "README.md does not link docs/index.md"


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_links_stay_in_the_repository_and_resolve(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    web = sorted(set(m.group(0) for m in _WEB.finditer(text)))
    assert not web, f"{page.relative_to(ROOT)} links outside the repository ({web})"
    broken = []
    for target in _links(text):
        path = target.split("#", 1)[0]
        if not path:
            continue  # an anchor on the same page
        if path.startswith("/") or ":" in path:
            broken.append(f"{target} (only relative links to files in the repository)")
        elif not (page.parent / path).resolve().exists():
            broken.append(f"{target} (no such file)")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {broken}"


def test_readme_gym_make_snippet_runs_and_prints_an_outcome() -> None:
    from scate_gym.env import OUTCOMES

    snippets = _code_blocks(README.read_text(encoding="utf-8"), "python")
    snippet = next((b for b in snippets if "gym.make(" in b), None)
    assert snippet is not None, "README.md has no ```python block with gym.make("
    out = io.StringIO()
    namespace: dict = {"__name__": "readme_snippet"}
    with contextlib.redirect_stdout(out):
        exec(compile(snippet, "README.md", "exec"), namespace)
    try:
        printed = out.getvalue().split()
        assert printed, "the README snippet printed nothing"
        assert printed[0] in (*OUTCOMES, "running"), f"first word {printed[0]!r} is no outcome"
    finally:
        env = namespace.get("env")
        if env is not None:
            env.close()


def _readme_commands() -> dict[str, list[str]]:
    """Every ``scate-*`` command line of README.md's ```bash blocks, by program name."""
    commands: dict[str, list[str]] = {}
    for block in _code_blocks(README.read_text(encoding="utf-8"), "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            for part in re.split(r"&&|;", line.split("#", 1)[0]):
                words = shlex.split(part)
                if words and words[0].startswith("scate-"):
                    commands.setdefault(words[0], []).append(part.strip())
    return commands


def test_readme_shows_the_five_pipeline_commands() -> None:
    shown = _readme_commands()
    missing = [c for c in PIPELINE if c not in shown]
    assert not missing, f"README.md's bash blocks do not show {missing}"


def _executable(program: str) -> str:
    local = Path(sys.executable).parent / program
    found = str(local) if local.exists() else shutil.which(program)
    if found is None:
        pytest.fail(f"{program} is not installed; run: pip install -c constraints.txt -e .")
    return found


@pytest.mark.parametrize("program", PIPELINE)
def test_readme_pipeline_command_answers_help(program: str) -> None:
    assert program in _readme_commands(), f"README.md no longer shows {program}"
    done = subprocess.run(
        [_executable(program), "--help"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, f"{program} --help exited {done.returncode}: {done.stderr}"
    assert f"usage: {program}" in done.stdout
    flags = {w.split("=", 1)[0] for c in _readme_commands()[program] for w in shlex.split(c)}
    unknown = sorted(f for f in flags if f.startswith("--") and f not in done.stdout)
    assert not unknown, f"README.md shows {program} with flags its --help lacks: {unknown}"


def _results_block(text: str) -> str:
    from scate_gym.bench.report import README_BEGIN, README_END

    assert text.count(README_BEGIN) == 1 and text.count(README_END) == 1, (
        f"README.md must hold {README_BEGIN} and {README_END} once each"
    )
    start = text.index(README_BEGIN)
    return text[start : text.index(README_END) + len(README_END)]


def test_readme_results_block_is_what_scate_bench_readme_writes() -> None:
    """The block between the results markers is what ``scate-bench readme DIR`` writes from
    the committed ``benchmarks/results/paper/summary.json``, or, while that summary has no
    paired comparisons, from the folder the block's first line names."""
    import json

    from scate_gym.bench.report import folder_readme_block, readme_source

    text = README.read_text(encoding="utf-8")
    block = _results_block(text)
    source = readme_source(text)
    assert source is not None, "the results block's first line must be <!-- source: DIR -->"
    paper = ROOT / "benchmarks" / "results" / "paper"
    summary = paper / "summary.json"
    if summary.is_file() and "paired" in json.loads(summary.read_text()):
        assert source == "benchmarks/results/paper", (
            "benchmarks/results/paper/summary.json has paired comparisons now; run: "
            "scate-bench readme benchmarks/results/paper"
        )
    assert (ROOT / source / "summary.json").is_file(), f"{source}/summary.json does not exist"
    expected = folder_readme_block(ROOT / source, source)
    assert block == expected, (
        f"README.md's results block is stale; run: scate-bench readme {source}"
    )


def test_scate_bench_readme_rewrites_only_the_block(tmp_path: Path) -> None:
    import json

    from scate_gym.cli.bench import main

    results = tmp_path / "res"
    results.mkdir()
    summary = {
        "suite": "t",
        "episodes": 4,
        "package_version": "0.0",
        "vehicles": ["suv"],
        "methods": ["scate", "oracle"],
        "by_vehicle_method": {
            "suv/oracle": {"episodes": 2, "counts": {"success": 2}, "provenance": "current"},
            "suv/scate": {"episodes": 2, "counts": {"success": 0}, "provenance": "stale"},
        },
        "paired": {
            "reference": "scate",
            "alpha": 0.05,
            "comparisons": [
                {
                    "vehicle": "suv",
                    "scene": "all",
                    "method": "oracle",
                    "winner": "oracle",
                    "p_value": 0.0123,
                },
            ],
        },
        "findings": [{"id": "f1", "verdict": "reproduced", "held": 2, "units": 3}],
    }
    (results / "summary.json").write_text(json.dumps(summary))
    readme = tmp_path / "README.md"
    readme.write_text("# T\n\nbefore\n<!-- results:begin -->\nold\n<!-- results:end -->\nafter\n")
    assert main(["readme", str(results), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# T\n\nbefore\n<!-- results:begin -->\n<!-- source: res -->\n")
    assert text.endswith("<!-- results:end -->\nafter\n") and "old" not in text
    assert "| scate | 0 / 2 (stale) |" in text
    assert "| oracle | 2 / 2 (better, p = 0.012) |" in text
    assert "- `f1`: reproduced (2 of 3)" in text
    assert main(["readme", str(results), "--readme", str(readme)]) == 0  # unchanged
    assert readme.read_text() == text
    readme.write_text("# no markers\n")
    assert main(["readme", str(results), "--readme", str(readme)]) == 2
    assert main(["readme", str(tmp_path / "none"), "--readme", str(readme)]) == 2
