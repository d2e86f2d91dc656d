"""The commands behind `jetx/cli.py`: one module per area.

`cli.py` only parses arguments and calls one `*_command` function here. A command calls library functions
(under `jetx.trainer`, `jetx.explain`, `jetx.viz`, ...) that return data, and does the printing, progress
display and file writing itself. Nothing in the library imports this package; only `jetx.cli` does.
"""
