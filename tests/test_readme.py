"""README.md is executable: every ```python block runs as pasted (each on its own, in a fresh Python
process, in a temporary directory), and the two set-up commands it gives name things that exist."""
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:      # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.S | re.M)


PYTHON_BLOCKS = _blocks("python")


def test_readme_has_python_and_setup_blocks():
    # the README shows a short example and a blade-spreading study (both run below), and two set-up commands
    assert len(PYTHON_BLOCKS) >= 2
    assert len(_blocks("bash")) >= 2


@pytest.mark.parametrize("k", range(len(PYTHON_BLOCKS)))
def test_readme_python_block_runs(k, tmp_path):
    """Block k runs by itself, as a reader pasting it would run it: a fresh interpreter (no name from
    another block, no runtime from the test session), the repository's package first on the path."""
    code = PYTHON_BLOCKS[k]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.pop("TI_ARCH", None)
    # the README's snippets are smoke-sized (seconds to a minute on 2 cores); 600 s only guards a hang
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, f"README python block {k} failed:\n{code}\n--- stderr ---\n{p.stderr[-4000:]}"
    assert p.stdout.strip(), f"README python block {k} printed nothing (each block ends with a print)"


def _setup_commands() -> list[list[str]]:
    cmds = []
    for block in _blocks("bash"):
        for line in block.splitlines():
            if line.strip():
                cmds.append([shlex.split(part) for part in line.split("&&")])
    return cmds


def test_readme_setup_commands_exist():
    """`pip install . && taichidem demo --out DIR` and `pip install -e ".[test]" && python -m pytest -q -n 2
    tests`: the console script, its subcommand and options, the extra and the test paths are real (the
    commands themselves are what CI's .ci/run runs: the demo is run by the CLI tests at smoke size)."""
    cmds = _setup_commands()
    assert len(cmds) == 2, cmds
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    from taichidem.app import cli

    # 1. pip install . && taichidem demo --out taichidem-demo
    install, demo = cmds[0]
    assert install[:2] == ["pip", "install"] and install[2] in (".", "-e")
    assert demo[0] == "taichidem" and project["scripts"]["taichidem"] == "taichidem.app.cli:main"
    args = cli.build_parser().parse_args(demo[1:])         # argparse exits (SystemExit) on an unknown option
    assert args.command == "demo" and args.func is cli._cmd_demo and args.out == demo[demo.index("--out") + 1]

    # 2. pip install -e ".[test]" && python -m pytest -q -n 2 tests
    install, test = cmds[1]
    assert install[:3] == ["pip", "install", "-e"]
    extra = re.fullmatch(r"\.\[(\w+)\]", install[3]).group(1)
    deps = project["optional-dependencies"][extra]
    assert any(d.startswith("pytest-xdist") for d in deps), "-n needs pytest-xdist in the extra"
    assert test[:3] == ["python", "-m", "pytest"] and "-n" in test
    # the positional arguments (not an option, not the value of -n / --dist / -m / -k) are test directories
    valued = {"-n", "--dist", "-m", "-k"}
    paths = [a for prev, a in zip(test[2:], test[3:]) if not a.startswith("-") and prev not in valued]
    assert paths and all((ROOT / a).is_dir() for a in paths), paths
    if "--dist" in test:
        assert test[test.index("--dist") + 1] in ("load", "loadscope", "loadfile", "loadgroup", "worksteal", "no")
    # CI runs the same tests (with its own -p/arch flags), in two parts whose marker selections are
    # complementary: "not external" while apt-get installs the external programs, then "external"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert f'pip install -q -e ".[{extra}]"' in ci
    assert '-m pytest -q -p no:cacheprovider -n 2 --dist loadgroup -m "not external" tests' in ci
    assert "-m pytest -q -p no:cacheprovider -n 2 --dist loadgroup -rs -m external tests" in ci
