"""Command-line entry points (argparse only): cdpr-eval, cdpr-train, cdpr-bag."""
