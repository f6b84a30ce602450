"""The README's `-n auto`: how many xdist workers the suite starts (tests/conftest.py)."""

from __future__ import annotations

import os

import pytest

from tests import conftest


@pytest.mark.parametrize(("cores", "load", "workers"), [(2, 0.5, 3), (2, 1.99, 3), (2, 2.0, 2), (2, 6.3, 2),
                                                        (4, 1.0, 6), (4, 4.0, 4), (1, 0.0, 1)])
def test_auto_adds_a_worker_for_every_two_cores_only_while_the_load_leaves_cores_free(
        cores: int, load: float, workers: int, pytestconfig: pytest.Config, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PYTEST_XDIST_AUTO_NUM_WORKERS", raising=False)
    monkeypatch.setattr("hpsctl.runtime.study.all_cores", lambda: cores)
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    assert conftest.pytest_xdist_auto_num_workers(pytestconfig) == workers


def test_auto_is_pytest_xdists_own_when_its_variable_is_set(pytestconfig: pytest.Config,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTEST_XDIST_AUTO_NUM_WORKERS", "5")
    assert conftest.pytest_xdist_auto_num_workers(pytestconfig) is None  # the next hook, xdist's, reads it


def test_without_a_load_average_the_machine_counts_as_busy(pytestconfig: pytest.Config,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PYTEST_XDIST_AUTO_NUM_WORKERS", raising=False)
    monkeypatch.setattr("hpsctl.runtime.study.all_cores", lambda: 2)
    monkeypatch.delattr(os, "getloadavg")
    assert conftest.pytest_xdist_auto_num_workers(pytestconfig) == 2
