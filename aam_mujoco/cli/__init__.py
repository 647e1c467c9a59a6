"""The `aam` command (layer 3): one module per subcommand, and the reports it writes and prints."""

from aam_mujoco.cli.app import main

__all__ = ["main"]
