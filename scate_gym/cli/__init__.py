"""Command-line entry points (argparse lives here only)."""
