"""README's interface snippets run as written (each in a fresh folder)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def interface_blocks() -> list[tuple[str, str]]:
    text = README.read_text()
    section = text[text.index("### Interfaces"):text.index("### Built-in policies")]
    return re.findall(r"```(python|bash)\n(.*?)```", section, flags=re.S)


def test_every_interface_has_a_snippet():
    assert len(interface_blocks()) == 6


@pytest.mark.parametrize("lang,code", interface_blocks(), ids=lambda x: x.split("\n")[0][:40])
def test_a_readme_snippet_runs_as_written(lang, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    needs = {"stable_baselines3": "stable_baselines3", "torchrl": "torchrl", "RecordVideo": "moviepy",
             "tensorboard": "tensorboard"}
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
