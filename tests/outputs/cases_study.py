"""Output cases of the study commands (see cases.py)."""

from __future__ import annotations

from .cases import Case

CASES: list[Case] = []
