"""Shared by the command-line tests: run ``diffgait`` in process and check a one-line refusal."""

from diffgait.cli import main


def run(capsys, *argv):
    """``(exit status, stdout, stderr)`` of ``diffgait ARGV``."""
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line(code, err, message):
    """A user error: exit 2, one line ``diffgait: error: ...`` holding ``message``."""
    assert code == 2 and err.startswith("diffgait: error: ") and err.count("\n") == 1, err
    assert message in err, err
