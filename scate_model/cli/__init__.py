"""Command-line entry points of scate-model (argparse only lives here)."""
