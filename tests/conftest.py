"""Shared test helpers."""

import copy

# A heap small and coarse enough (W = 4 cm, t_c = 4e-4 s) to run in seconds: the scene,
# feed, preparation and sampling of a real run, not its physics at the paper's scale.
TINY_HEAP = {
    "geometry": {"width": 0.04, "feed_zone_width": 0.015},
    "feed": {"kind": "step", "q1": 11e-4, "q2": 35e-4, "t_change": 0.0, "ramp": 0.02},
    "contact": {"collision_time": 4e-4},
    "run": {"duration": 0.04, "seed": 0, "threads": 1},
    "preparation": {"base_height": 0.004, "relax_time": 0.01, "duration": 0.08,
                    "steady_window": 0.04},
    "sampling": {"window": 0.02, "interval": 0.005, "snapshot_interval": 0.04},
    "feeder": {"drop_height": 0.03},
}


def tiny_heap_config(**over) -> dict:
    """TINY_HEAP with some sections' keys replaced: tiny_heap_config(run={"seed": 2})."""
    cfg = copy.deepcopy(TINY_HEAP)
    for k, v in over.items():
        cfg[k] = {**cfg.get(k, {}), **v}
    return cfg

