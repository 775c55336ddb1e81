"""The bench scripts' argument types (bench/arg_types.py): nonsense counts and numbers refused by
argparse with exit status 2 and no traceback, before a bench does any work."""

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))
import arg_types  # noqa: E402  (bench/, as the scripts import it)


@pytest.mark.parametrize("kind, good, bad", [
    (arg_types.positive_int, {"1": 1, "200": 200}, ["0", "-3", "2.5", "x", ""]),
    (arg_types.nonnegative_int, {"0": 0, "7": 7}, ["-1", "1e3", "nan"]),
    (arg_types.positive_float, {"3e-4": 3e-4, "2": 2.0}, ["0", "-1e-3", "nan", "inf", "lots"]),
    (arg_types.fraction, {"0": 0.0, "0.95": 0.95, "1": 1.0}, ["-0.1", "1.5", "nan", "-inf"]),
])
def test_each_type_takes_its_range_and_refuses_the_rest(kind, good, bad):
    assert {text: kind(text) for text in good} == good
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            kind(text)


def test_a_bench_script_refuses_zero_rounds_before_any_work():
    out = subprocess.run([sys.executable, str(BENCH / "record_speed.py"), "--rounds", "0"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert out.stderr.strip().splitlines()[-1] == "record_speed.py: error: argument --rounds: '0' is not at least 1"
    assert out.stdout == ""  # not even the machine line: nothing ran
