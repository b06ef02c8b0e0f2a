"""References: the paper's trajectories, timed trajectories and their waypoint lists."""
