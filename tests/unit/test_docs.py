"""The README and the guide kept true: every ``flightstack`` command line they show parses with
the real argument parser, the tutorials' runnable blocks run, every option of every
sub-command is in the built command-line reference, and the README stays short with links
that resolve."""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from flightstack.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
SKIP_DIRS = {"_build", "_api"}


def doc_files() -> list[Path]:
    """The README, BENCHMARKS.md (a page of the guide) and every page of the guide."""
    pages = [
        p
        for p in sorted(DOCS.rglob("*.md"))
        if not SKIP_DIRS.intersection(p.relative_to(DOCS).parts)
    ]
    return [ROOT / "README.md", ROOT / "BENCHMARKS.md", *pages]


@dataclass(frozen=True)
class Shown:
    """One command line as a page shows it; ``refused`` when the page shows it being refused
    (a block marked ``<!-- refused -->``, with the error it prints on the next line)."""

    where: str  # file:line
    text: str
    refused: bool = False
    says: str = ""


FENCE = re.compile(r"^\s*(```|~~~)\s*\{?([\w-]*)")
INLINE = re.compile(r"(?<!`)`([^`\n]+)`(?!`)")
# what may stand before the program's name on a shown line: a prompt, a venv's bin directory,
# environment assignments, a scheduling wrapper
PREFIX = re.compile(
    r"^(?:\$\s+)?(?:(?:[A-Z_][A-Z0-9_]*=\S*|sudo|taskset\s+-c\s+\S+|nohup|time)\s+)*"
    r"(?:\S*/)?flightstack(?:\s|$)"
)
OUTPUT_ONLY = ("text", "output")  # fences that show what a program printed


def _blocks(text: str) -> list[tuple[int, str, list[str], bool]]:
    """(first line number, language, lines, marked refused) of each fenced block."""
    out = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        prev = next((ln.strip() for ln in reversed(lines[:i]) if ln.strip()), "")
        j = i + 1
        while j < len(lines) and not FENCE.match(lines[j]):
            j += 1
        out.append((i + 2, m.group(2), lines[i + 1 : j], prev == "<!-- refused -->"))
        i = j + 1
    return out


def command_lines(path: Path, text: str | None = None) -> list[Shown]:
    """Every ``flightstack ...`` line of a page: in code blocks (``\\`` continuations joined;
    in a block with ``$`` prompts only the prompted lines) and in inline code spans."""
    text = path.read_text() if text is None else text
    found: list[Shown] = []
    for first, lang, lines, refused in _blocks(text):
        if lang in OUTPUT_ONLY:
            continue
        prompted = any(ln.lstrip().startswith("$ ") for ln in lines)
        k = 0
        while k < len(lines):
            line, start = lines[k].strip(), first + k
            k += 1
            if not PREFIX.match(line) or (prompted and not line.startswith("$ ")):
                continue
            while line.endswith("\\") and k < len(lines):
                line = line[:-1].rstrip() + " " + lines[k].strip()
                k += 1
            says = lines[k].strip() if refused and k < len(lines) else ""
            found.append(Shown(f"{path.name}:{start}", line, refused, says))
    in_fence = False
    for n, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        if not in_fence:
            for span in INLINE.findall(line):
                if PREFIX.match(span.strip()):
                    found.append(Shown(f"{path.name}:{n}", span.strip()))
    return found


class ParseError(Exception):
    pass


def _raising(parser: argparse.ArgumentParser) -> None:
    def error(message: str) -> None:
        raise ParseError(message)

    parser.error = error  # type: ignore[method-assign]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _raising(sub)


def _parser() -> argparse.ArgumentParser:
    parser = build_parser()
    parser.allow_abbrev = False
    _raising(parser)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.allow_abbrev = False  # the docs must spell each option out
    return parser


def argv_of(text: str) -> tuple[list[str], bool]:
    """The arguments after ``flightstack``, up to the first shell operator or comment, and
    whether the line elides the rest (``...``). Synopsis marks are read as a user would:
    ``[...]`` is optional (taken), ``a|b`` alternatives (the first)."""
    lexer = shlex.shlex(text, posix=True, punctuation_chars=";&|<>")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    tokens = list(lexer)
    i = next(k for k, t in enumerate(tokens) if t == "flightstack" or t.endswith("/flightstack"))
    argv: list[str] = []
    elided = False
    for tok in tokens[i + 1 :]:
        if tok and set(tok) <= set(";&|<>"):
            break
        if tok in ("...", "…"):
            elided = True
            continue
        tok = tok.replace("[", "").replace("]", "")
        if not tok:
            continue
        if "|" in tok and not tok.startswith(("udp", "tcp", "serial")):
            tok = tok.split("|")[0]
        argv.append(tok)
    return argv, elided


def check(shown: Shown, parser: argparse.ArgumentParser | None = None) -> str | None:
    """None when the line parses; otherwise what the parser said."""
    parser = parser or _parser()
    try:
        argv, elided = argv_of(shown.text)
    except ValueError as exc:  # an unbalanced quote
        return f"cannot split: {exc}"
    if not argv:
        return None  # the program named in prose
    if argv[0].endswith(":"):
        return None  # what it printed ("flightstack sim: error: ...")
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if len(argv) == 1 and argv[0] in subs.choices:
        return None  # a sub-command named in prose
    try:
        parser.parse_args(argv)
    except ParseError as exc:
        if elided and str(exc).startswith("the following arguments are required"):
            return None
        return str(exc)
    except SystemExit:  # --help, --version
        return None
    return None


def test_the_checker_finds_lines_and_fails_on_a_renamed_option():
    page = (
        "Run `flightstack sim --controller gc --task nt01` or\n\n```sh\n"
        ".venv/bin/flightstack vehicle --link udpout:127.0.0.1:14550 \\\n    --lockstep &\n"
        "flightstack sim --controler gc   # a typo\n```\n\n```text\nflightstack sim --x\n```\n"
        "<!-- refused -->\n```\n$ flightstack sim --mass-scale -1\nflightstack sim: error: no\n```\n"
    )
    lines = command_lines(Path("page.md"), page)
    assert [s.where for s in lines] == ["page.md:4", "page.md:6", "page.md:14", "page.md:1"]
    assert lines[0].text.endswith("--lockstep &")
    assert check(lines[0]) is None and check(lines[3]) is None
    assert "unrecognized arguments: --controler" in check(lines[1])
    assert lines[2].refused and lines[2].says == "flightstack sim: error: no"
    assert "invalid choice" in check(Shown("x", "flightstack sim --engine warp"))
    assert "must be > 0" in check(Shown("x", "flightstack sim --mass-scale -1"))
    # an option cut short is refused too: the docs spell options out
    assert "unrecognized" in check(Shown("x", "flightstack sim --contr gc"))
    assert check(Shown("x", "flightstack offboard --task nt03 ...")) is None


def test_every_command_line_in_the_readme_and_the_guide_parses():
    parser = _parser()
    shown = [s for p in doc_files() for s in command_lines(p)]
    assert len(shown) > 100, "the extraction found too few command lines"
    bad = [
        f"{s.where}: {s.text}\n    -> {err}"
        for s in shown
        if not s.refused and (err := check(s, parser))
    ]
    assert not bad, "command lines in the docs the parser refuses:\n" + "\n".join(bad)


def test_the_refusals_the_docs_show_are_the_refusals_the_program_gives(tmp_path):
    """Each command of a block marked refused exits 2 with the error the page shows."""
    shown = [s for p in doc_files() for s in command_lines(p) if s.refused]
    assert len(shown) >= 3
    for s in shown:
        argv, _ = argv_of(s.text)
        out = subprocess.run(
            [sys.executable, "-m", "flightstack", *argv],
            capture_output=True, text=True, timeout=120, cwd=tmp_path,
        )  # fmt: skip
        assert out.returncode == 2, f"{s.where}: {s.text} exited {out.returncode}"
        assert s.says and s.says.split(" ...")[0].rstrip(".") in out.stderr, (
            f"{s.where}: the page says {s.says!r}, the program {out.stderr.strip()!r}"
        )


def test_every_exit_code_is_in_the_table_of_errors():
    from flightstack.cli import common
    from flightstack.runtime import offboard

    codes = {v for m in (common, offboard) for k, v in vars(m).items() if k.startswith("EXIT_")}
    table = (DOCS / "reference" / "errors.md").read_text()
    listed = {int(c) for c in re.findall(r"^\| (\d+) \|", table, re.M)}
    assert codes and codes <= listed, f"exit codes missing from errors.md: {codes - listed}"


# options the pages name that belong to the benchmarks and test tools, not to flightstack:
# each must still be an option of the script named
OTHER_PROGRAMS = {
    "--closed-loop": "bench/bench_control.py",
    "--compare-telemetry": "bench/bench_realtime.py",
    "--fresh": "bench/pi_check.py",
    "--rotorpy-python": "bench/bench_loop.py",
    "--seconds": "bench/bench_mavlink.py",
    "--start": "bench/bench_lockstep.py",
    "--write-from": "tests/spread.py",
}


def all_options() -> set[str]:
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {s for sub in subs.choices.values() for a in sub._actions for s in a.option_strings}


def test_every_option_the_prose_names_exists():
    """An option named on its own in the text (`--prestream-s`) must still be an option of a
    sub-command (or of the benchmark or tool it belongs to)."""
    known = all_options()
    for opt, script in OTHER_PROGRAMS.items():
        assert f'"{opt}"' in (ROOT / script).read_text(), f"{script} has no option {opt}"
    bad = []
    for path in doc_files():
        in_fence = False
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if FENCE.match(line):
                in_fence = not in_fence
                continue
            for span in [] if in_fence else INLINE.findall(line):
                m = re.match(r"^(--[a-z][a-z0-9-]*)", span.strip())
                if m and m.group(1) not in known and m.group(1) not in OTHER_PROGRAMS:
                    bad.append(f"{path.name}:{n}: {span}")
    assert not bad, "options named in the docs that no command has:\n" + "\n".join(bad)


def test_the_readme_is_short_and_its_links_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert len(targets) > 30
    missing = [t for t in targets if "://" not in t and not (ROOT / t).exists()]
    assert not missing, f"README links to files that do not exist: {missing}"


# --- the tutorials' runnable blocks -----------------------------------------------------------

MARK = re.compile(r"<!-- runnable(?:\s+(\w[\w-]*):\s*(.*?))?\s*-->\s*\n```(\w+)\n(.*?)\n```", re.S)


def runnable_blocks(path: Path) -> list[tuple[str | None, str, str, str]]:
    """(sub-command, extra arguments, language, code) of each block marked runnable."""
    return [(m[0] or None, m[1], m[2], m[3]) for m in MARK.findall(path.read_text())]


TUTORIALS = sorted(p for p in (DOCS / "tutorials").glob("*.md") if runnable_blocks(p))


def test_the_tutorials_mark_blocks_to_run():
    names = {p.stem for p in TUTORIALS}
    assert {"waypoints", "own-urdf", "add-controller"} <= names


@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.stem)
def test_a_tutorials_runnable_blocks_run(tmp_path, page):
    """Each marked block, in order, in one fresh directory, as a user would paste them; a
    marker ``runnable sim: ARGS`` appends ARGS to that sub-command (a short duration)."""
    bindir = Path(sys.executable).parent
    assert (bindir / "flightstack").exists(), "the flightstack entry point is not installed"
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}", "MPLBACKEND": "Agg"}
    for sub, extra, lang, code in runnable_blocks(page):
        if lang == "python":
            cmd = [sys.executable, "-c", code]
        else:
            assert lang in ("sh", "bash", "console"), f"{page.name}: cannot run a {lang} block"
            wrapper = ""
            if sub:
                wrapper = (
                    f'flightstack() {{ if [ "$1" = {shlex.quote(sub)} ]; then '
                    f'command flightstack "$@" {extra}; else command flightstack "$@"; fi; }}\n'
                )
            cmd = ["bash", "-e", "-o", "pipefail", "-c", wrapper + code]
        out = subprocess.run(
            cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
        )
        assert out.returncode == 0, (
            f"{page.name}: a runnable block failed ({out.returncode}):\n{code}\n"
            f"--- stdout\n{out.stdout[-3000:]}\n--- stderr\n{out.stderr[-3000:]}"
        )


# --- the generated command-line reference -----------------------------------------------------


def test_every_option_of_every_sub_command_is_in_the_built_reference(tmp_path):
    """Builds the reference page alone (the guide's conf.py, its cli.md) and looks for every
    sub-command and every option string in the HTML."""
    src = tmp_path / "src"
    (src / "reference").mkdir(parents=True)
    shutil.copy(DOCS / "conf.py", src / "conf.py")
    shutil.copytree(DOCS / "_ext", src / "_ext")
    (src / "_static").mkdir()
    shutil.copy(DOCS / "reference" / "cli.md", src / "reference" / "cli.md")
    (src / "reference" / "errors.md").write_text("# Errors\n")
    (src / "index.md").write_text("# Index\n\n```{toctree}\nreference/cli\nreference/errors\n```\n")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-q",
            "-W",
            "-E",
            "-b",
            "html",
            str(src),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    html = (tmp_path / "html" / "reference" / "cli.html").read_text()
    html = re.sub(r"<[^>]+>", "", html).replace("&#8209;", "-").replace("&#8211;", "--")
    parser = build_parser()
    missing = []
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for name, sub in action.choices.items():
            if f"flightstack {name}" not in html:
                missing.append(name)
            for opt in sub._actions:
                if isinstance(opt, argparse._HelpAction):
                    continue  # -h/--help: every command has it; sphinx-argparse leaves it out
                missing += [f"{name} {s}" for s in opt.option_strings if s not in html]
    assert not missing, f"not in the built command-line reference: {missing}"
