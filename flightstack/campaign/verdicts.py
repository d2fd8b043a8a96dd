"""The verdicts of a thesis report, read back from its Markdown, so that two runs of the
campaign (on two machines, say) can be held to each other on what they conclude rather than
on their last digits.

A verdict is what a reader takes away: a claim's mark per policy, the gazebo table's two
yes/no columns and its conclusions, each actuator flight's outcome (ok, diverged, or
*sensitive* for a flight marked † that its nudged flights do not all see diverge) and the
actuator section's checks.  Numbers are left out, except the counts of the checks.
"""

from __future__ import annotations

import re

from flightstack.campaign.plan import ACTUATOR_CONTROLLERS, ACTUATOR_GROUP, GAZEBO_GROUP

_MARK = re.compile(r"^  - `([^`]+)`: \*\*([^*]+)\*\*")
_CHECKS = ("Diverged:", "Both thesis claims hold under:", "Under no effect", "Sensitive (")


def _outcome(cell: str) -> str:
    """ok or diverged; *sensitive* for a flight marked † that did not diverge in every one of
    its nudged flights (whether it crosses the bound is its last bits' matter)."""
    if "†" in cell and not ("diverged" in cell and "diverges in" not in cell):
        return "sensitive"
    return "diverged" if "diverged" in cell else cell.replace("†", "").strip("* ")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def read(text: str) -> dict[str, str]:
    """Verdicts by a key naming where they stand (section, row or claim, policy)."""
    out: dict[str, str] = {}
    section = claim = task = ""
    for line in text.splitlines():
        if line.startswith("## "):
            section, claim, task = line[3:], "", ""
        elif line.startswith("**NT0"):
            task = line.strip("* ")
        elif line.startswith("- ") and not line.startswith("- `"):
            claim = line[2:]
        elif m := _MARK.match(line):
            out[f"{section} | {claim} | {m.group(1)}"] = m.group(2)
        elif line.startswith("| ") and not line.startswith("|---"):
            _row(out, section, task, _cells(line))
        elif line.startswith(_CHECKS):
            out[f"{section} | {line.split(':')[0]}"] = line
        elif line.startswith("Protected HC and FC") and (m := re.search(r"mm: ([^)]+)\)", line)):
            out[f"{section} | protected HC and FC"] = m.group(1)
        elif line.startswith("- `") and "HC beats FC on attitude" in line:
            out[f"{section} | {line[2:].split(':')[0]} | delay"] = line
    return out


def _row(out: dict[str, str], section: str, task: str, cells: list[str]) -> None:
    if section == GAZEBO_GROUP and len(cells) == 8 and cells[1] != "policy":
        label = cells[0].replace(" †", "")
        out[f"{section} | {label} | {cells[1]}"] = f"attitude {cells[6]}, position {cells[7]}"
    elif section == ACTUATOR_GROUP and len(cells) == 13 and cells[0] in ACTUATOR_CONTROLLERS:
        where = f"{section} | {task} {cells[0]} {cells[1]} | {cells[2]}"
        out[where] = f"off {_outcome(cells[3])}, on {_outcome(cells[8])}"


def compare(a: str, b: str) -> tuple[int, list[str]]:
    """(verdicts the two reports share, lines naming each verdict they disagree on)."""
    va, vb = read(a), read(b)
    same = sum(1 for k in va if vb.get(k) == va[k])
    diff = [
        f"{k}: {va.get(k, '(absent)')} / {vb.get(k, '(absent)')}"
        for k in sorted(set(va) | set(vb))
        if va.get(k) != vb.get(k)
    ]
    return same, diff
