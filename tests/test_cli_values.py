"""The command line's value forms (pvtol.interface.cli.values): ranges, intervals, lags, numbers."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from pvtol.interface.cli import values


def test_grid_range():
    assert values.grid_range("m_p=0.1:0.3:3")[0] == "m_p"
    np.testing.assert_allclose(values.grid_range("m_p=0.1:0.3:3")[1], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(values.grid_range("l_p=0.4,0.5")[1], [0.4, 0.5])
    for bad in ("m_p=0.1:0.3", "m_p", "=1,2", "m_p=0.1:0.3:0", "m_p=a,b"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected NAME=LO:HI:N"):
            values.grid_range(bad)


def test_interval_lag_and_numbers():
    assert values.interval("m_p=0.15:0.6") == ("m_p", (0.15, 0.6))
    with pytest.raises(argparse.ArgumentTypeError, match="expected NAME=LO:HI"):
        values.interval("m_p=0.1")
    assert values.lag("0.02") == 0.02 and values.lag("0.02,0.03") == (0.02, 0.03)
    with pytest.raises(argparse.ArgumentTypeError, match="TAU_U1,TAU_U2"):
        values.lag("1,2,3")
    positive = values.number("a number > 0 (s)", 0.0, strict=True)
    assert positive("0.5") == 0.5
    for bad in ("0", "-1", "nan", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="allowed: a number > 0"):
            positive(bad)
    assert values.number("any", allow_inf=True)("inf") == float("inf")
    assert values.integer(1)("3") == 3
    with pytest.raises(argparse.ArgumentTypeError, match="must be >= 1"):
        values.integer(1)("0")
    assert values.number_or_distribution("0.3") == 0.3 and values.number_or_distribution("uniform:1:2") == "uniform:1:2"
    with pytest.raises(argparse.ArgumentTypeError, match="not a number"):
        values.number_or_distribution("abc")
