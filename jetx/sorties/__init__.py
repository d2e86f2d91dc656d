"""Recorded sorties: Tacview ACMI recordings, state logs and live telemetry into jetx episodes.

acmi (the ACMI 2.x reader), recording (files, zips, state logs), geodesy (WGS84 -> local frame),
estimate (samples -> 1 s steps), engine (thrust from throttle), episodes (selection, splitting, states and
features), tables (the features table and states sidecar), grading (a tree's return), live (Tacview
real-time telemetry client). It reads jetx.trainer's features, tasks and trees; nothing there reads it.
"""
