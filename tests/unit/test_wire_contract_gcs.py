"""docs/wire-contract.md's GCS section says what the autopilot does."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from autopilot import cli, command_checks, commands
from quadsil import px4modes

DOC = (Path(__file__).resolve().parents[2] / "docs" / "wire-contract.md").read_text()


def test_trajectory_ids_in_the_doc_are_the_autopilots() -> None:
    row = next(line for line in DOC.splitlines() if line.startswith("| 1 | trajectory id"))
    doc_ids = {int(i): n for i, n in re.findall(r"(\d) (paper|circle|helix|figure8|hover)", row)}
    assert doc_ids == command_checks.TRAJECTORY_IDS
    assert commands.MAV_CMD_USER_1 == 31010 and "MAV_CMD_USER_1 (31010)" in DOC
    assert px4modes.SUB_AUTO_TRAJECTORY == 32 and "sub mode 32" in DOC


def test_bind_ports_in_the_doc_are_the_cli_defaults() -> None:
    args = cli.parse_args([])
    assert f"| GCS (`--gcs`, `--gcs-bind`) | {args.gcs_bind} " in DOC
    assert f"| API (`--api`, `--api-bind`) | {args.api_bind} " in DOC


@pytest.mark.parametrize(
    ("p", "name", "kw"),
    [
        ([0, math.nan, math.nan, math.nan], "paper", {}),
        (
            [1, 2.0, 0.5, 30.0],
            "circle",
            {"radius_m": 2.0, "omega_radps": 0.5, "duration_s": 30.0, "center_m": (0, 0, 0)},
        ),
        ([3, 1.5, math.nan, math.nan], "figure8", {"a_m": 1.5, "b_m": 1.5, "center_m": (0, 0, 0)}),
    ],
)
def test_trajectory_request_decodes_the_params(p, name, kw) -> None:
    assert command_checks.trajectory_request([*p, math.nan, math.nan, math.nan]) == (name, kw)


@pytest.mark.parametrize(
    "p",
    [[9, 0, 0, 0], [math.nan, 0, 0, 0], [0.5, 0, 0, 0], [1, -1.0, 0, 0], [1, math.inf, 0, 0],
     [0, math.nan, math.nan, 1e9]],
)  # fmt: skip
def test_trajectory_request_refuses_bad_params(p) -> None:
    with pytest.raises(ValueError):
        command_checks.trajectory_request([*p, math.nan, math.nan, math.nan])
