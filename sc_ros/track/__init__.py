"""3D multi-object tracking of detector output (numpy + scipy only; no ROS, no torch).

``Tracker`` (tracker.py): per class, a constant-velocity Kalman filter on the ground plane
(kalman.py) and Hungarian association on bird's-eye-view centre distance and left-image box
overlap (gates, then track recovery, then depth outliers; duplicate tracks merged; classes of one
group, e.g. pedestrian and cyclist, tracked as one kind of object); camera frame, or an
odometry-compensated frame when ego poses are given.
"""

from sc_ros.track.tracker import (
                                  CLASS_PARAM_NAMES,
                                  DEFAULT_CLASS_PARAMS,
                                  TRACKED_CLASSES,
                                  ClassParams,
                                  Track,
                                  Tracker,
                                  TrackerConfig,
                                  format_class_groups,
                                  parse_class_groups,
)

__all__ = ["CLASS_PARAM_NAMES", "DEFAULT_CLASS_PARAMS", "TRACKED_CLASSES", "ClassParams", "Track", "Tracker",
           "TrackerConfig", "format_class_groups", "parse_class_groups"]
