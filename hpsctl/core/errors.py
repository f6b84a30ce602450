"""The one error type that reaches the user as a single line."""


class HpsctlError(Exception):
    """A problem the user can fix: the message names it and says how."""



# What to install for analyze and --plot, which the default install leaves out (the README installs
# from a checkout, with pip install -e).
ANALYSIS_EXTRA = "pip install -e '.[analysis]' in hpsctl's checkout"
