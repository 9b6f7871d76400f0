# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line returns exit codes and messages, never tracebacks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from pixel_displacement import cli

REPO = Path(__file__).resolve().parents[1]


def test_help_exits_zero(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "info" in out and cli.PROG in out


def test_unknown_subcommand_is_a_usage_error(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_info_prints_gpu_and_versions(gpu_info, capsys):
    assert cli.main(["info"]) == 0
    out = capsys.readouterr().out
    assert gpu_info.renderer in out
    assert gpu_info.blender_version in out
    assert cli.addon_version() in out


def test_failure_is_a_message_not_a_traceback(capsys):
    def run(args):
        """Always fails."""
        raise ValueError("the height image is missing")

    cli.SUBCOMMANDS["fail"] = (lambda parser: None, run)
    try:
        assert cli.main(["fail"]) == 1
    finally:
        del cli.SUBCOMMANDS["fail"]
    err = capsys.readouterr().err
    assert "the height image is missing" in err
    assert "Traceback" not in err


def test_blender_cli_tool_from_another_directory(tmp_path):
    result = subprocess.run(
        [sys.executable, os.fspath(REPO / "tools" / "blender_cli.py"), "info"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "GPU renderer:" in result.stdout
    assert "Traceback" not in result.stderr
