"""The README's examples run as written (issue 10 §6).

Every line of its ``sh`` blocks (except the ``make`` targets, which this suite is part of) is
run with bash from a fresh folder that holds a copy of ``data/``, with ``.venv/bin/`` meaning
the environment running the tests; its ``python`` notebook block is executed too.
"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BIN = Path(sys.executable).parent


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.M | re.S)


def _shell_commands() -> list[str]:
    cmds = []
    for block in _blocks("sh"):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line and not line.startswith("make "):
                cmds.append(line)
    return cmds


COMMANDS = _shell_commands()


def test_readme_has_the_documented_commands():
    joined = "\n".join(COMMANDS)
    for sub in ("analyse", "solve", "controller", "report", "-m assistme_study"):
        assert sub in joined


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """A folder like a fresh clone's, as far as the examples need: data/."""
    d = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "data", d / "data")
    return d


@pytest.mark.parametrize("cmd", COMMANDS)
def test_readme_shell_example_runs(fresh, cmd):
    if " report " in f" {cmd} " and "FILES" not in subprocess.run(
            [str(BIN / "assistme-study"), "report", "--help"], capture_output=True,
            text=True, timeout=60).stdout:
        pytest.skip("report FILES... --out DIR is implemented on the issue-8 branch")
    r = subprocess.run(["bash", "-c", cmd.replace(".venv/bin/", f"{BIN}/")], cwd=fresh,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{cmd}\n{r.stderr}"
    assert "Traceback" not in r.stderr


def test_readme_notebook_block_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    (code,) = [b for b in _blocks("python") if "import assistme_study as am" in b][:1]
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    # the caveat beside the power call says what the call gives: '≤ 4', bound at_most, for
    # both targets, 4 being the smallest size it tries
    need = ns["need"]
    assert list(need["target"]) == [0.8, 0.9]
    assert list(need["bound"]) == ["at_most", "at_most"] and list(need["text"]) == ["≤ 4"] * 2
    call = code[code.index("need = am.power("):]
    caveat = call[:call.index("```") if "```" in call else len(call)]
    assert "participants=[4, 8, 12]" in caveat
    for words in ("'≤ 4' with bound 'at_most', for 80% and 90%", "already reached at n = 4, "
                  "the smallest size tried", "fewer may do"):
        assert words in " ".join(x.lstrip("# ").strip() for x in caveat.splitlines()), words


def test_readme_error_example_is_what_the_cli_prints(tmp_path):
    block = re.search(r"^\$ assistme-study analyse bad\.csv\n(error: .*)$", README, re.M)
    assert block is not None
    (tmp_path / "bad.csv").write_text("participant,condition,time_s,collisions\n"
                                      "1,NA,110,0\n1,RB,120,-1\n")
    r = subprocess.run([str(BIN / "assistme-study"), "analyse", "bad.csv"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr == block.group(1) + "\n"


def test_backend_status_after_import_as_am():
    code = "import assistme_study as am; print(am.solver.backend_status())"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip()


def test_python_dash_m_from_another_directory(tmp_path):
    r = subprocess.run([sys.executable, "-m", "assistme_study", "--help"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "analyse" in r.stdout
