"""CLI command modules, one per concern; mounted by hapticlog.cli."""
