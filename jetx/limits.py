"""Bounds of every count and size a user can ask for (one home; the CLI and the library both check them).

A value outside is refused with the valid range in the message, so that a typo cannot start a job that
never ends (``--episodes 99999999999999999999999``) or ask for an array no machine holds, and an input
file cannot make jetx allocate more memory than its size suggests (a few MB of Parquet that expand to
hundreds of millions of rows).
"""

from __future__ import annotations

from jetx.errors import JetxError

SEED_MAX = 2**32 - 1        # seeds are 32-bit: 0..SEED_MAX
MAX_EPISODES = 100_000      # online episodes of one run (the paper's runs have 200)
MAX_PREFS = 100_000_000     # preference budget of one run
MAX_ROLLOUTS = 100_000      # evaluation episodes per agent (the paper's: 100)
MAX_LEAVES = 10_000         # reward-tree leaf limit (the paper's: 100)
MAX_COUNT = 100_000_000     # transitions collected or gradient steps taken by `jetx pretrain`

# Recorded sorties (`jetx import`, `jetx grade --live`; jetx.sorties)
MAX_RECORDING_BYTES = 2 * 1024**3   # one recording's text, uncompressed (a zip member is checked before reading)
MAX_ZIP_RATIO = 200                 # uncompressed / compressed size of a zipped recording (ACMI text: ~10-30)
MAX_LIVE_LINE_BYTES = 1024**2       # one line of a live telemetry stream
MAX_LIVE_EPISODE_S = 4 * 3600.0     # a live episode longer than this is graded and a new one begins
MAX_SORTIE_STEPS = 100_000          # 1 s steps of one imported episode (about 28 hours)

# Web servers (`jetx view`, `jetx label`) and the 3D views.
MAX_CONNECTIONS = 512       # browser connections one server takes at once (a page uses a few)

# Input tables (`jetx fit`, `score`, `query`: jetx.trainer.reward.tabular).
ID_MIN = -(2**63)           # trajectory ids are int64, read exactly (never through float64)
ID_MAX = 2**63 - 1
MAX_TABLE_ROWS = 20_000_000         # rows of one trajectories or preferences file (the paper's data: ~10^5)
MAX_TABLE_BYTES = 4 * 2**30         # a CSV file's size, or a Parquet file's uncompressed data, in bytes
MAX_TABLE_COLUMNS = 10_000          # columns of one input table
MAX_PARQUET_ROW_GROUPS = 100_000    # row groups of one Parquet file
MAX_PARQUET_FOOTER_BYTES = 64 * 2**20  # a Parquet file's metadata (footer), in bytes
MAX_FEATURE_NAME_CHARS = 256        # a feature (column) name, in characters


def check_seed(seed: object, option: str = "--seed") -> int:
    """`seed` as an int in 0..SEED_MAX; JetxError naming `option` and the valid range otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
        raise JetxError(f"{option} must be an integer in 0..{SEED_MAX}, got {seed!r}")
    return seed


def check_feature_name(name: str, source: str) -> str:
    """`name` if it is a usable feature name (at most MAX_FEATURE_NAME_CHARS characters, no lone
    surrogates: text every output format can hold); JetxError naming `source` otherwise."""
    if len(name) > MAX_FEATURE_NAME_CHARS:
        raise JetxError(f"{source}: a feature name of {len(name)} characters (at most {MAX_FEATURE_NAME_CHARS}): "
                        f"{name[:40]!r}...")
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        raise JetxError(f"{source}: feature name {name!r} is not valid Unicode text (a lone surrogate)") from None
    return name
