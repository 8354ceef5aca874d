"""Every code block of the README runs as written, so none can rot: the Python blocks in order
as one script (each builds on the names of the ones before, as a reader would type them), in a
new process in a scratch folder; the TOML blocks as scene files given to ``powerbalance run``;
the command lines as commands; the printed table of ``powerbalance run`` against a run.

The installation lines of the first screen are left to CI, which runs them on a clean clone
(``.ci/run``); the command-line synopsis is not a command."""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")

pytestmark = pytest.mark.slow


def blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README, flags=re.M | re.S)


def _env(tmp_path) -> dict:
    return {**os.environ, "POWERBALANCE_CACHE": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}


def _scratch(tmp_path) -> Path:
    """A scratch folder that holds what the README's paths name (tests/data)."""
    work = tmp_path / "work"
    (work / "tests").mkdir(parents=True)
    (work / "tests" / "data").symlink_to(ROOT / "tests" / "data")
    return work


def test_the_readme_has_the_blocks_this_test_runs():
    assert len(blocks("python")) >= 5 and len(blocks("toml")) >= 2 and len(blocks("bash")) >= 2


def _scripts() -> list[str]:
    """The Python blocks as scripts: those that read like one session, in order, as one; a block
    with its own ``if __name__ == "__main__":`` (Dask's workers import the file that starts them)
    on its own."""
    python = blocks("python")
    session = [b for b in python if "__main__" not in b]
    return ["\n\n".join(session)] + [b for b in python if "__main__" in b]


@pytest.mark.parametrize("k", range(len(_scripts())))
def test_python_blocks_run(k, tmp_path):
    work = _scratch(tmp_path)
    (work / "readme.py").write_text(_scripts()[k], encoding="utf-8")
    out = subprocess.run([sys.executable, "readme.py"], cwd=work, capture_output=True, text=True, env=_env(tmp_path))
    assert out.returncode == 0, out.stderr[-3000:]


@pytest.mark.parametrize("k", range(len(blocks("toml"))))
def test_toml_blocks_are_scene_files_that_run(k, tmp_path):
    work = _scratch(tmp_path)
    (work / "scene.toml").write_text(blocks("toml")[k], encoding="utf-8")
    out = subprocess.run([sys.executable, "-m", "powerbalance", "run", "scene.toml", "--t1", "2", "--json"], cwd=work,
                         capture_output=True, text=True, env=_env(tmp_path))
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["n"] >= 1


def _commands() -> list[str]:
    found = []
    for block in blocks("bash"):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith("powerbalance "):
                found.append(line)
    return found


@pytest.mark.parametrize("line", _commands())
def test_command_lines_run(line, tmp_path):
    work = _scratch(tmp_path)
    argv = shlex.split(line)
    out = subprocess.run([sys.executable, "-m", "powerbalance", *argv[1:]], cwd=work, capture_output=True, text=True,
                         env=_env(tmp_path))
    assert out.returncode == 0, out.stderr[-2000:]


def test_the_printed_table_is_what_run_prints(tmp_path):
    """The README's `powerbalance run` output, line for line, but for the wall time."""
    shown = next(b for b in blocks("text") if b.startswith("scene reference"))
    out = subprocess.run([sys.executable, "-m", "powerbalance", "run"], capture_output=True, text=True, env=_env(tmp_path))
    assert out.returncode == 0, out.stderr[-2000:]
    strip = lambda text: [line for line in text.strip().splitlines() if not line.startswith("wall time")]
    assert strip(out.stdout) == strip(shown)
