"""What each `hpsctl` command does: one module per command, with the dashboard and the plots."""

__all__ = []
