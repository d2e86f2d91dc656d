"""What the flying and training commands of `jetx/cli.py` do, minus argument parsing: `fly` (`jetx fly`,
`jetx demo`) and `train` (`jetx train`, `jetx eval`, `jetx runs`, with their progress display)."""
