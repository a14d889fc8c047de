"""Run `twip` in the test's own process (not a test module): tests/test_cli_*.py share it."""
from twip_bringup.cli import main


def run_cli(argv, capsys):
    """(exit status, stderr) of `twip argv` in this process (argparse exits by SystemExit)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err
