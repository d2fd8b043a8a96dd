"""Every numeric option of every sub-command refuses what it cannot take, by name, exit 2.

The test walks the argparse tree, so an option added later is covered without anyone
remembering to add it here; an option declared with a bare ``float`` or ``int`` fails.
"""

from __future__ import annotations

import argparse

import pytest

from flightstack.cli import build_parser, main
from flightstack.cli.numbers import POSITIVE, PROBABILITY, GeoPoint, Number, SystemIds, Triple


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def _required(p: argparse.ArgumentParser) -> list[str]:
    """The arguments a sub-command cannot parse without (positionals, required options)."""
    out: list[str] = []
    for a in p._actions:
        if not a.option_strings and a.choices is not None:
            out.append(next(iter(a.choices)))
        elif a.option_strings and a.required:
            out.append(a.option_strings[0])
            if a.nargs != 0:
                out.append(next(iter(a.choices)))
    return out


def _numeric_options() -> list[tuple[str, str, Number | Triple, list[str]]]:
    cases = []
    for name, p in _subparsers().items():
        for a in p._actions:
            if isinstance(a.type, (Number, Triple, GeoPoint, SystemIds)):
                cases.append((name, a.option_strings[0], a.type, _required(p)))
    return cases


CASES = _numeric_options()


def test_no_option_takes_a_bare_float_or_int():
    bare = [
        f"{name} {a.option_strings or a.dest}"
        for name, p in _subparsers().items()
        for a in p._actions
        if a.type in (float, int)
    ]
    assert not bare, f"declare these with flightstack.cli.numbers types: {bare}"


def test_the_walk_finds_the_numeric_options():
    found = {(name, opt) for name, opt, _, _ in CASES}
    assert {("sim", "--mass-scale"), ("vehicle", "--loss"), ("offboard", "--rate-hz")} <= found
    assert {("experiments", "--workers"), ("tune", "--duration-s"), ("demo", "--rate-hz")} <= found
    assert len(found) >= 30


@pytest.mark.parametrize(
    ("command", "option", "kind", "required"),
    CASES,
    ids=[f"{c[0]}{c[1]}" for c in CASES],
)
def test_bad_numbers_exit_2_naming_the_option(command, option, kind, required, capsys):
    for value in kind.invalid_examples():
        with pytest.raises(SystemExit) as exc:
            main([command, *required, f"{option}={value}"])
        err = capsys.readouterr().err
        assert exc.value.code == 2, (option, value)
        assert f"argument {option}" in err, (option, value, err)
        assert "Traceback" not in err


@pytest.mark.parametrize(
    ("command", "option", "kind", "required"),
    CASES,
    ids=[f"{c[0]}{c[1]}" for c in CASES],
)
def test_defaults_are_inside_their_ranges(command, option, kind, required):
    p = _subparsers()[command]
    (action,) = [a for a in p._actions if option in a.option_strings]
    if action.default is not None:
        text = (
            ",".join(map(str, action.default)) if isinstance(kind, Triple) else str(action.default)
        )
        assert kind(text) == action.default


def test_number_types_accept_their_range_and_say_it():
    assert POSITIVE("1e-9") == 1e-9 and POSITIVE.describe() == "> 0"
    assert PROBABILITY("0") == 0.0 and PROBABILITY.describe() == "in [0, 1)"
    for bad in ("1", "-0.1", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            PROBABILITY(bad)
    assert Number(int, low=1)("3") == 3
    assert Triple()("1,-2,3.5") == (1.0, -2.0, 3.5)


def test_options_that_conflict_exit_2_naming_the_field(capsys):
    code = main(["vehicle", "--rate-hz", "300", "--physics-hz", "1000"])
    err = capsys.readouterr().err
    assert code == 2 and "physics_hz" in err and "rate_hz" in err
    code = main(["sim", "--wind-m-s", "3,0,0"])
    err = capsys.readouterr().err
    assert code == 2 and "--aero on" in err
    code = main(["sim", "--control-hz", "100", "--delay-ms", "15"])
    err = capsys.readouterr().err
    assert code == 2 and "delay_ms" in err and "whole number of control periods" in err
    code = main(["experiments", "thesis", "--policies", "exact,bogus"])
    err = capsys.readouterr().err
    assert code == 2 and "--policies" in err and "bogus" in err


def test_results_filters_flags_however_the_store_keeps_them():
    """``--where mavlink=True``: the store keeps that flag as 0/1, a configuration's as JSON
    booleans; either compares as a flag (it once matched no row)."""
    from flightstack.cli.results import parse_where

    fields = {"mavlink", "saturate", "ep_norm_m"}
    assert parse_where("mavlink=True", fields)({"mavlink": 1})
    assert not parse_where("mavlink=true", fields)({"mavlink": 0})
    assert parse_where("mavlink!=True", fields)({"mavlink": 0})
    assert parse_where("saturate=false", fields)({"saturate": False})
    assert not parse_where("saturate=True", fields)({"saturate": False})
    assert parse_where("ep_norm_m<0.01", fields)({"ep_norm_m": 0.005})
