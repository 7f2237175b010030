"""Trackers (frame, event, cascade, icp) and the paper's evaluation protocol."""
