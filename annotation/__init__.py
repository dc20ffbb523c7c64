"""Projects, trajectories, segments, clips, pairs, assignments, judgements and aggregation."""
