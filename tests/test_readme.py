"""The README's Quick start runs as written: every command of its shell blocks (the Quick start
block and the first-run table's), in order, in an empty folder, as a user types them (through
bash, globs and all, with ``warpose`` this checkout's), each exiting 0 with the files it says
it makes.

The only change to a command is the one the README itself allows: where it says "add
`--budget X` to `demo` and `infer`", that option is added to those commands that give no
budget of their own, so the block runs in about a minute, not a quarter of an hour. ``warpose
view`` serves until Ctrl-C: it is started, its page fetched, then stopped with SIGINT (exit 0).
A command this file has no check for fails the test, so a new README command gets one.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from faultkit import default_signals, timeout_s  # waits scaled by WARPOSE_TEST_TIMEOUT_SCALE (default 4)

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def section(text: str, title: str) -> str:
    """The text of the README's ``## title`` section, up to the next ``## `` heading."""
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", text, re.S | re.M)
    assert m, f"README.md has no section '## {title}'"
    return m.group(1)


def commands(text: str) -> list[str]:
    """The commands of the section's ```bash blocks, one a line, their comments cut off."""
    out = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, re.S | re.M):
        for line in block.splitlines():
            line = re.split(r"\s#\s|\s#$", " " + line, maxsplit=1)[0].strip()
            if line and not line.startswith("#"):
                out.append(line)
    return out


def small_budget(text: str) -> tuple[str, set[str]]:
    """The budget option the README says the commands may take, and for which commands."""
    m = re.search(r"add `(--budget \S+)` to `(\w+)` and `(\w+)`", " ".join(text.split()))
    assert m, "the Quick start no longer says which small budget its commands may take"
    return m.group(1), {m.group(2), m.group(3)}


QUICK = section(README, "Quick start")
BUDGET, BUDGETED = small_budget(QUICK)


def as_run(cmd: str) -> str:
    """The command as the test runs it: the README's small budget added where it allows one."""
    words = shlex.split(cmd)
    if len(words) > 1 and words[0] == "warpose" and words[1] in BUDGETED and "--budget" not in words:
        return f"{cmd} {BUDGET}"
    return cmd


def _option(words, name):
    return words[words.index(name) + 1] if name in words else None


def _files(folder: Path, *names):
    for n in names:
        f = folder / n
        assert f.is_file() and f.stat().st_size > 0, f"{f} was not written"


def check(words: list[str], p: subprocess.CompletedProcess, cwd: Path) -> None:
    """What each command says it makes."""
    command, out = words[1], _option(words, "--out")
    if command == "demo":
        assert "mean joint error" in p.stdout, p.stdout
        for phase in ("rendering", "searching"):
            assert phase in p.stderr, (phase, p.stderr)
        assert "compiling kernels" in p.stderr or "kernels: cached" in p.stderr, p.stderr
        if out is not None:
            _files(cwd / out, "demo.png", "demo_result.json", "demo.usda", "demo_cloud.ply")
            assert "writing" in p.stderr, p.stderr
    elif command == "synth":
        n = int(_option(words, "-n"))
        _files(cwd / out, "intrinsics.json", *[f"{i:04d}{s}" for i in range(n)
                                                for s in ("_depth.png", "_cloud.ply", "_truth.json")])
    elif command == "infer":
        inputs = [w for w in words[2:] if not w.startswith("-") and w not in (out, _option(words, "--budget"))]
        n = sum(len(list(cwd.glob(w))) for w in inputs)
        assert n > 0, inputs
        results = sorted((cwd / out).glob("*_result.json"))
        assert len(results) == n, (n, results)
        for r in results:
            _files(cwd / out, r.name.replace("_result.json", ".png"), r.name.replace("_result.json", ".usda"))
    elif command == "eval":
        n = len(list((cwd / words[2]).glob("*_result.json")))
        assert f"{n} result(s)" in p.stdout and "Joint*" in p.stdout, p.stdout
    elif command == "export":
        _files(cwd, out)
    else:
        pytest.fail(f"README command without a check in tests/test_readme.py: {' '.join(words)}")


def serve_and_stop(cmd: str, cwd: Path, env: dict) -> None:
    """``warpose view``: it prints its address, the page answers, Ctrl-C stops it with exit 0."""
    proc = subprocess.Popen(["bash", "-c", f"exec {cmd}"], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=default_signals)
    try:
        line = proc.stdout.readline()  # printed once the server listens
        assert line.startswith("warpose view: http://127.0.0.1:"), (line, proc.poll())
        url = line.split()[2]
        with urllib.request.urlopen(url, timeout=timeout_s(60)) as r:
            assert r.status == 200 and b"<html" in r.read(4096).lower()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=timeout_s(60))
        assert proc.returncode == 0, (proc.returncode, err[-2000:])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_the_quick_start_and_first_run_commands_run_as_the_readme_gives_them(tmp_path):
    cmds = commands(QUICK)
    assert len(cmds) >= 7, cmds  # the Quick start's block, and the first-run table's
    names = [shlex.split(c)[1] for c in cmds]
    assert {"demo", "synth", "infer", "eval", "view", "export"} <= set(names), names
    assert all(c.startswith("warpose ") for c in cmds), cmds
    # `warpose` on the PATH is this checkout's (the installed one may be another's)
    bindir = tmp_path / "bin"
    bindir.mkdir()
    shim = bindir / "warpose"
    shim.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} -m warpose "$@"\n')
    shim.chmod(0o755)
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}", "MPLBACKEND": "Agg",
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    work = tmp_path / "work"
    work.mkdir()
    for cmd in cmds:
        run = as_run(cmd)
        words = shlex.split(run)
        if words[1] == "view":
            serve_and_stop(run, work, env)
            continue
        p = subprocess.run(["bash", "-c", run], cwd=work, env=env, capture_output=True, text=True,
                           timeout=timeout_s(600))
        assert p.returncode == 0, (run, p.stderr[-3000:])
        assert "Traceback" not in p.stderr, (run, p.stderr[-3000:])
        check(words, p, work)


def test_the_readme_parser_reads_commands_comments_and_the_small_budget():
    """The parts the test above relies on, on a made-up section (so a parser bug cannot pass it
    by reading nothing)."""
    text = ("intro\n```bash\nwarpose demo --out d     # makes d/demo.png\n# a comment line\n\n"
            "warpose infer a/*.png --out f --budget 1e7\n```\n```python\nwarpose.infer(x)\n```\n"
            "To try them, add `--budget 2e6` to\n`demo` and `infer`: quick.\n")
    assert commands(text) == ["warpose demo --out d", "warpose infer a/*.png --out f --budget 1e7"]
    assert small_budget(text) == ("--budget 2e6", {"demo", "infer"})
    assert section("## A\none\n## Quick start\ntwo\n```bash\nx\n```\n## Next\nthree\n", "Quick start") == \
        "two\n```bash\nx\n```\n"
    assert as_run("warpose demo --out demo") == f"warpose demo --out demo {BUDGET}"
    assert as_run("warpose infer x --budget 1e8") == "warpose infer x --budget 1e8"  # its own budget stays
    assert as_run("warpose eval fits --data data") == "warpose eval fits --data data"
