"""Locate ../shared/data (real SPH files beside the repository) for the tests.

``shared_data("phantom/adiabatic_00000.h5")`` returns the path, or skips the test with a
clear message when the file is absent -- except under CI (CI=true), where an absent file
is a failure: CI must test against the real files.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def in_ci():
    return os.environ.get("CI", "").strip().lower() == "true"


def missing(message):
    """Skip the test with ``message``, or fail it under CI=true: CI must run everything
    its requirements install and everything ../shared holds."""
    if in_ci():
        pytest.fail(message + "; CI=true, so this is a failure, not a skip")
    pytest.skip(message)


def shared_data(relative=""):
    """Path to ``SHARED_DATA / relative``; skip (or fail under CI=true) if it is missing."""
    path = SHARED_DATA / relative
    if not path.exists():
        missing(f"real test data not found: {path} (expected ../shared/data beside the "
                "repository, see its README.md)")
    return path
