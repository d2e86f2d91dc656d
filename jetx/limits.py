"""Bounds of every count and size a user can ask for (one home; the CLI and the library both check them).

A value outside is refused with the valid range in the message, so that a typo cannot start a job that
never ends (``--episodes 99999999999999999999999``) or ask for an array no machine holds.
"""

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
TRAJ_ID_MAX = 2**63 - 1     # trajectory ids are SQLite integers (int64)
