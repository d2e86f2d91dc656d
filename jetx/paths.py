"""Where jetx finds the files it ships: `ASSETS_DIR` holds the pretrained dynamics, the ORR reference
data, the jet mesh and the JSBSim system files."""

from pathlib import Path

ASSETS_DIR: Path = Path(__file__).resolve().parent / "assets"
