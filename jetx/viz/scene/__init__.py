"""3D flights: the web viewer, Rerun and Tacview replays, and the geometry they share.

* `run_view`: `RunView`, a run read into memory for the views (every trajectory with its leaves,
  predicted and oracle rewards); start reading here;
* `geometry`: poses and interpolated paths of both jets from the stored states; `paths`: the web
  viewer's scene content (coloured path segments, extent, camera poses); `mesh`: the shipped low-poly
  jet mesh; `glb`: a small glTF writer for coloured line segments;
* `playback`: `Playback`, the clock, playback controls and camera modes shared by the viewer and the
  labelling pages, with their one locking rule; `ground`: the ground under a scene;
  `step_text`: the per-timestep text (leaf rule, rewards) the views show;
* `viewer`: the viser web viewer (`jetx view`); `replay`: `jetx replay` to Rerun (`rerun_export`) or
  Tacview (`acmi`) files;
* `sample_run`: a synthetic run store for trying, testing and benchmarking the views.

The views only read runs (see docs/viewer.md).
"""
