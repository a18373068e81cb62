import subprocess
import sys

from cov2pose.cli import SUBCOMMANDS, build_parser


def test_every_subcommand_is_registered_with_help():
    parser = build_parser()
    text = parser.format_help()
    for name in SUBCOMMANDS:
        assert name in text


def test_no_command_prints_help_and_fails():
    proc = subprocess.run([sys.executable, "-m", "cov2pose.cli"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "COMMAND" in proc.stdout
