"""KITTI object metrics: ``kitti`` (the pure evaluation function), ``loader`` (folders),
``report`` (table, JSON, plots), ``cli`` (``sc-ros eval``), ``synthetic`` (KITTI-like test data)."""
