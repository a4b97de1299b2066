"""README.md tells the truth: its example commands parse (every sub-command's --help knows
each option the example uses) and every wall time it quotes is a measured BENCHMARKS.md
figure (issue 18)."""

import re
from pathlib import Path

import pytest

from heapflow.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
#: README with every run of whitespace as one space (phrases broken across lines).
FLAT = " ".join(README.split())
BENCHMARKS = (ROOT / "BENCHMARKS.md").read_text()

#: Sub-commands with a second level.
GROUPS = {"bench"}


def readme_commands() -> list[str]:
    """Every ``heapflow ...`` command of README.md: code blocks and inline code."""
    found = []
    for block in re.findall(r"```bash\n(.*?)```", README, flags=re.S):
        found += [line for line in block.splitlines() if line.strip()]
    found += re.findall(r"`(heapflow [^`]+)`", README)
    cmds = []
    for text in found:
        for part in text.split("&&"):
            part = " ".join(part.split())
            if part.startswith("heapflow "):
                cmds.append(part)
    return sorted(set(cmds))


def _subcommand(cmd: str) -> list[str]:
    words = cmd.replace("\\|", "|").split()[1:]
    sub = [words[0]]
    if words[0] in GROUPS and len(words) > 1:
        sub.append(words[1])
    return sub


def test_readme_has_commands():
    cmds = readme_commands()
    assert len(cmds) >= 10
    assert "heapflow demo --quick" in cmds


@pytest.mark.parametrize("cmd", readme_commands())
def test_readme_command_parses(cmd, capsys):
    sub = _subcommand(cmd)
    assert main([*sub, "--help"]) == 0, cmd
    help_text = capsys.readouterr().out
    for opt in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*|-[a-z])\b", cmd):
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", help_text), (cmd, opt)


def readme_wall_times() -> list[str]:
    """The numbers of every "N s wall" / "N min wall" / "N h wall" in README.md."""
    return re.findall(r"(\d+(?:\.\d+)?) (?:s|min|h) wall", FLAT)


def test_every_time_in_the_readme_is_a_measured_benchmark():
    times = readme_wall_times()
    assert len(times) >= 4
    flat = " ".join(BENCHMARKS.split())
    for value in times:
        assert re.search(rf"(?<![\d.]){re.escape(value)}(?![\d.])", flat), value
    # each quoted time sits in a sentence with the date of its benchmark
    for m in re.finditer(r"\d+(?:\.\d+)? (?:s|min|h) wall", FLAT):
        near = FLAT[max(0, m.start() - 400):m.end() + 300]
        assert re.search(r"2026-12-\d\d", near), m.group(0)
    # no unmeasured estimates
    for vague in (r"a few minutes", r"about \d+(?:-\d+)? minutes", r"about \d+ min\b"):
        assert not re.search(vague, FLAT), vague


def test_the_quick_demo_benchmark_rows_have_date_and_command():
    i = BENCHMARKS.index("## Quick demo")
    section = BENCHMARKS[i:i + 3000]
    assert "2026-12-17" in section and "heapflow demo --quick" in section
