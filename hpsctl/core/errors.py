"""The one error type that reaches the user as a single line."""

__all__ = ["ANALYSIS_EXTRA", "HpsctlError", "install_command"]


class HpsctlError(Exception):
    """A problem the user can fix: the message names it and says how."""



def install_command(extra: str) -> str:
    """The command that installs an extra, as the README's setup has it (a venv in hpsctl's checkout, `.venv`):
    the same words in each missing-extra error and in the help of each option that needs one."""
    return f".venv/bin/pip install -e '.[{extra}]'"


# What to install for analyze and --plot, which the default install leaves out.
ANALYSIS_EXTRA = f"{install_command('analysis')} in hpsctl's checkout"
