"""README's snippets run as written (each in a fresh folder), its commands parse, CI runs its test
command exactly, and no link in README or docs/ leaves the repository."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


ROOT = README.parent


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, code) of every fenced block, in order."""
    return re.findall(r"^```(\w*)\n(.*?)^```$", text, flags=re.S | re.M)


def interface_blocks() -> list[tuple[str, str]]:
    text = README.read_text()
    section = text[text.index("### Interfaces"):text.index("## The learners")]
    return [(lang, code) for lang, code in fenced_blocks(section) if lang in ("python", "bash")]


def snippet_blocks() -> list[tuple[str, str]]:
    """Every python block of README (the simulator's and the interfaces'), and the interfaces' bash."""
    python = [(lang, code) for lang, code in fenced_blocks(README.read_text()) if lang == "python"]
    return python + [(lang, code) for lang, code in interface_blocks() if lang == "bash"]


def test_every_interface_has_a_snippet():
    assert len(interface_blocks()) == 6


def test_every_snippet_is_run_here():
    langs = [lang for lang, _ in fenced_blocks(README.read_text())]
    assert langs.count("python") + langs.count("bash") == len(snippet_blocks()) == 7


def shell_blocks() -> list[str]:
    return [code for lang, code in fenced_blocks(README.read_text()) if lang == ""]


def test_ci_runs_the_test_command_written_in_readme():
    test_command = next(b.strip() for b in shell_blocks() if "pytest" in b)
    assert test_command in (ROOT / ".ci" / "run").read_text().splitlines()


def test_every_tirelay_command_in_readme_parses():
    from tirelay.cli import build_parser

    commands = [c.strip() for b in shell_blocks() for line in b.splitlines()
                for c in line.split("#")[0].split("&&") if c.strip().startswith("tirelay ")]
    assert len(commands) >= 10
    for c in commands:
        if "|" in c or "[" in c:  # `bench env | bench train`, `[TEXT]`: alternatives, not one command
            continue
        build_parser().parse_args(shlex.split(c)[1:])


# Pages other engineers are writing; README's index already names them.
PLANNED_PAGES = {"docs/planner.md", "docs/faults.md"}


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {slug(m) for m in re.findall(r"^#+ (.*)$", path.read_text(), flags=re.M)}


def test_no_link_leaves_the_repository():
    pages = [README, *sorted((ROOT / "docs").rglob("*.md"))]
    bad = []
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if dest.is_relative_to(ROOT) and str(dest.relative_to(ROOT)) in PLANNED_PAGES:
                continue
            if not dest.is_relative_to(ROOT) or not dest.exists():
                bad.append(f"{page.relative_to(ROOT)}: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not bad, bad


def test_nothing_points_at_the_internal_model_contract():
    hits = []
    for path in [README, *ROOT.glob("docs/**/*"), *ROOT.glob("tirelay/**/*.py"), *ROOT.glob("kernels/*.py"),
                 *ROOT.glob("train/**/*"), *ROOT.glob("tests/*.py")]:
        if path.is_file() and path.suffix in (".md", ".py", ".toml") and path != Path(__file__):
            text = path.read_text()
            hits += [f"{path.relative_to(ROOT)}: {w}" for w in ("shared/MODEL.md", "../shared", "MODEL.md §",
                                                               "MODEL §") if w in text]
    assert not hits, hits


@pytest.mark.slow
@pytest.mark.parametrize("lang,code", snippet_blocks(), ids=lambda x: x.split("\n")[0][:40])
def test_a_readme_snippet_runs_as_written(lang, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    needs = {"stable_baselines3": "stable_baselines3", "torchrl": "torchrl", "benchmarl": "benchmarl",
             "RecordVideo": "moviepy", "tensorboard": "tensorboard"}
    for word, module in needs.items():
        if word in code:
            pytest.importorskip(module)
    if lang == "python":
        exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
        if "RecordVideo" in code:
            assert (tmp_path / "videos" / "rl-video-episode-0.mp4").stat().st_size > 1000
        return
    for line in code.splitlines():  # bash: run the tirelay lines (not the TensorBoard server)
        cmd = shlex.split(line.split("#")[0])
        if cmd and cmd[0] == "tirelay":
            res = subprocess.run([sys.executable, "-m", "tirelay.cli", *cmd[1:]], capture_output=True, text=True,
                                 timeout=300)
            assert res.returncode == 0, res.stderr
    assert list((tmp_path / "runs" / "tb" / "tensorboard").glob("events.out.tfevents.*"))
