# Parameters of stereo_centernet_node (ROS 2 params-file format).
# Usage: stereo_centernet_node --ros-args --params-file config/stereo_centernet.yaml
# Read-only parameters need a restart; the others apply live (ros2 param set).
# "/**" matches any namespace and node name, so the file also applies under a namespace
# (ros2 launch ... namespace:=stereo) or a renamed node (-r __node:=...).
/**:
  ros__parameters:
    # Checkpoint file (.pt). Empty: the model shipped in models/. (read-only)
    model_path: ''
    # Inference device: cpu, cuda or cuda:N. (read-only)
    device: cpu
    # Inference engine: auto (the fastest installed here, logged at start), torch, openvino or onnxruntime; a missing engine falls back to torch. (read-only)
    backend: auto
    # Inference precision: auto (bf16 where the CPU has bf16 units, else fp32), fp32, bf16, or int8
    # (OpenVINO only: post-training quantised network, about 2x faster on AVX2, Car AP_3D@0.7 -0.9;
    # calibrated once, cached). (read-only)
    precision: auto
    # Fixed network input width in pixels (multiple of 32); 0 = camera-normalised input (the
    # default: focal length resampled to the model's training focal). (read-only)
    input_width: 0
    # Fixed network input height in pixels (multiple of 32); 0 = camera-normalised. (read-only)
    input_height: 0
    # Pixel budget of the camera-normalised network input; larger images are scaled further
    # (logged once, reported in diagnostics). 0 = no budget.
    max_input_pixels: 300000
    # Minimum centre-heatmap score of a published detection.
    score_threshold: 0.25
    # Per-class score thresholds replacing score_threshold for those classes, as
    # CLASS=SCORE,... (e.g. Pedestrian=0.15,Cyclist=0.15); empty = the model's own.
    class_score_thresholds: ""
    # Only detections of this centre score or more hide others (occlusion screening, alignment
    # pixel mask and pixel budget), so a lower score_threshold only adds detections.
    occluder_min_score: 0.25
    # Occlusion screening: a nearer detection hides another only if its box covers this fraction of the other's box height in rows (0 = the paper: columns only).
    occlusion_min_row_overlap: 0.3
    # Published score of a detection the dense alignment did not refine (occluded, window-edge minimum): its centre score times this (1 = plain centre score).
    unrefined_score_factor: 0.7
    # Weight of the depth term of the published score: times (1 - w) + w * P, P the chance that the rig resolves the box's depth to a quarter of its length (0 = off).
    depth_confidence: 0.5
    # Minimum vertex-heatmap score for a keypoint to be used.
    keypoint_threshold: 0.1
    # Maximum detections per frame (top-K of the heatmap).
    max_detections: 50
    # Dense photometric alignment: none, all, or screened (visible only).
    dense_alignment: screened
    # Keypoint constraints of the box solve (four = the paper).
    keypoint_strategy: four
    # Box yaw: network (held at the network's angle) or solve (the paper).
    orientation: network
    # Apply the checkpoint's dimension refiner (if it has one) before the box solve.
    dims_refiner: true
    # Alignment depth window half-width as a fraction of the solved depth (widened on an edge minimum).
    align_window_fraction: 0.15
    # Smallest alignment depth window half-width in metres.
    align_window_min_m: 1.0
    # Alignment coarse disparity step in pixels.
    align_search_step_px: 0.75
    # Alignment pixels of all objects of a frame together (each object at most 2000; over the budget each keeps its pixels of strongest gradient).
    align_pixel_budget: 12000
    # Drop objects whose box solve leaves an RMS reprojection residual above this (pixels; scaled up for boxes taller than 100 px).
    solve_max_residual_px: 20.0
    # Classes to publish; names the model does not have are ignored (with a warning unless default).
    class_names: [Car, Pedestrian, Cyclist]
    # Farthest published detection in metres (camera z); 0 = the depth range of the model's training data.
    max_depth: 0.0
    # Lifetime of published markers in seconds (0 = forever).
    marker_lifetime: 0.5
    # Render ~/debug_image while someone subscribes.
    publish_debug_image: true
    # Conversion, network and geometry on three threads (frame n+1 prepared while the network runs on n). (read-only)
    pipelined: false
    # Synchroniser queue length per input topic. (read-only)
    queue_size: 5
    # Approximate-time stereo synchronisation instead of exact. (read-only)
    approximate_sync: false
    # Largest stamp spread in an approximate set (0 = no limit). (read-only)
    approximate_sync_tolerance_seconds: 0.0
    # Subscribe with the system default QoS instead of sensor-data QoS. (read-only)
    use_system_default_qos: false
    # Input QoS reliability: auto (match the publishers: reliable if they all are), best_effort, reliable. (read-only)
    input_reliability: auto
    # Image input: raw (sensor_msgs/Image) or compressed (CompressedImage on <image topic>/compressed). (read-only)
    image_transport: raw
    # Seconds without CameraInfo (while images arrive) before it is reported.
    camera_info_timeout: 2.0
    # Seconds between /diagnostics messages. (read-only)
    diagnostics_period: 1.0
    # WARN when p95 processing time exceeds this (ms).
    diag_warn_processing_ms: 500.0
    # ERROR when p95 processing time exceeds this (ms).
    diag_error_processing_ms: 5000.0
    # Track detections: Detection3D.id = id of confirmed tracks, ~/tracks state.
    tracking: true
    # nav_msgs/Odometry of the rig (child frame: a body frame at the left camera); empty: track in the camera frame. (read-only)
    odom_topic: ''
    # Axes of the odometry child frame: body (x fwd, z up) or optical. (read-only)
    odom_child_axes: body
    # Classes tracked as one kind of object (one track, the likelier class published): groups separated by ',', classes by '+'; empty: every class on its own.
    track_class_groups: Pedestrian+Cyclist
    # Detections of one class group whose left boxes overlap by this 2D IoU are one object (the highest-scored kept for tracking; 0 = off).
    track_same_object_iou: 0.7
    # Matched frames before a Car track is confirmed and published (birth).
    track_car_min_hits: 2
    # Missed frames a confirmed Car track survives (death at the next).
    track_car_max_misses: 10
    # Car association gate at depth 0 (m, ground-plane centre distance).
    track_car_gate_m: 4.0
    # Growth of the Car gate per metre of depth (m/m).
    track_car_gate_per_m: 0.1
    # Car Mahalanobis gate in innovation standard deviations (0 = off).
    track_car_gate_sigma: 5.0
    # Car white-acceleration noise density of x and z (m^2/s^3).
    track_car_q_pos: 0.5
    # Car white-acceleration noise density of yaw (rad^2/s^3).
    track_car_q_yaw: 1.0
    # Missed frames a tentative Car track survives (0: dies at its first miss).
    track_car_tentative_max_misses: 0
    # Car track recovery (2nd association stage): min 2D IoU of a detection with a track's last box (0 = off).
    track_car_recover_iou: 0.3
    # Factor on both Car gates in the recovery stage and the duplicate test.
    track_car_recover_gate_scale: 2.0
    # Car depth outliers (3rd stage): min 2D IoU with a confirmed track's last box to match at any 3D distance, depth not used (0 = off).
    track_car_outlier_iou: 0.5
    # Min 2D IoU of an unmatched Car track's last box with a matched detection for it to be a duplicate (deleted; 0 = off).
    track_car_merge_iou: 0.5
    # A Car velocity within this many standard deviations of zero is published as zero (0 = off).
    track_car_still_sigma: 2.0
    # A new Car track whose box overlaps a live track's last box by this 2D IoU or more is contested (0 = off).
    track_car_contested_iou: 0.3
    # Matched frames before a contested Car track is confirmed.
    track_car_contested_min_hits: 3
    # Car tracks missed for more frames take no box-overlap match (recovery and depth-outlier stages).
    track_car_box_max_misses: 5
    # Car detections scored lower are not tracked (published without an id).
    track_car_detection_min_score: 0.0
    # Car association (1st stage): pairs whose left boxes overlap by less 2D IoU are not allowed (0 = off).
    track_car_min_iou: 0.3
    # With the camera matrix, box overlaps use a Car track's box carried to its predicted position once it has missed this many frames (0 = always).
    track_car_predict_box_misses: 2
    # A deleted confirmed Car track is remembered this long for re-identification, its id taken by a new track confirmed near its prediction (s; 0 = off).
    track_car_reid_max_s: 3.0
    # Car re-identification gate in innovation standard deviations of the two predicted positions.
    track_car_reid_sigma: 5.0
    # Matched frames before a Pedestrian track is confirmed and published (birth).
    track_pedestrian_min_hits: 2
    # Missed frames a confirmed Pedestrian track survives (death at the next).
    track_pedestrian_max_misses: 10
    # Pedestrian association gate at depth 0 (m, ground-plane centre distance).
    track_pedestrian_gate_m: 1.5
    # Growth of the Pedestrian gate per metre of depth (m/m).
    track_pedestrian_gate_per_m: 0.05
    # Pedestrian Mahalanobis gate in innovation standard deviations (0 = off).
    track_pedestrian_gate_sigma: 5.0
    # Pedestrian white-acceleration noise density of x and z (m^2/s^3).
    track_pedestrian_q_pos: 0.5
    # Pedestrian white-acceleration noise density of yaw (rad^2/s^3).
    track_pedestrian_q_yaw: 4.0
    # Missed frames a tentative Pedestrian track survives (0: dies at its first miss).
    track_pedestrian_tentative_max_misses: 0
    # Pedestrian track recovery (2nd association stage): min 2D IoU of a detection with a track's last box (0 = off).
    track_pedestrian_recover_iou: 0.3
    # Factor on both Pedestrian gates in the recovery stage and the duplicate test.
    track_pedestrian_recover_gate_scale: 2.0
    # Pedestrian depth outliers (3rd stage): min 2D IoU with a confirmed track's last box to match at any 3D distance, depth not used (0 = off).
    track_pedestrian_outlier_iou: 0.5
    # Min 2D IoU of an unmatched Pedestrian track's last box with a matched detection for it to be a duplicate (deleted; 0 = off).
    track_pedestrian_merge_iou: 0.5
    # A Pedestrian velocity within this many standard deviations of zero is published as zero (0 = off).
    track_pedestrian_still_sigma: 2.0
    # A new Pedestrian track whose box overlaps a live track's last box by this 2D IoU or more is contested (0 = off).
    track_pedestrian_contested_iou: 0.3
    # Matched frames before a contested Pedestrian track is confirmed.
    track_pedestrian_contested_min_hits: 3
    # Pedestrian tracks missed for more frames take no box-overlap match (recovery and depth-outlier stages).
    track_pedestrian_box_max_misses: 5
    # Pedestrian detections scored lower are not tracked (published without an id).
    track_pedestrian_detection_min_score: 0.25
    # Pedestrian association (1st stage): pairs whose left boxes overlap by less 2D IoU are not allowed (0 = off).
    track_pedestrian_min_iou: 0.0
    # With the camera matrix, box overlaps use a Pedestrian track's box carried to its predicted position once it has missed this many frames (0 = always).
    track_pedestrian_predict_box_misses: 2
    # A deleted confirmed Pedestrian track is remembered this long for re-identification, its id taken by a new track confirmed near its prediction (s; 0 = off).
    track_pedestrian_reid_max_s: 3.0
    # Pedestrian re-identification gate in innovation standard deviations of the two predicted positions.
    track_pedestrian_reid_sigma: 5.0
    # Matched frames before a Cyclist track is confirmed and published (birth).
    track_cyclist_min_hits: 2
    # Missed frames a confirmed Cyclist track survives (death at the next).
    track_cyclist_max_misses: 10
    # Cyclist association gate at depth 0 (m, ground-plane centre distance).
    track_cyclist_gate_m: 2.5
    # Growth of the Cyclist gate per metre of depth (m/m).
    track_cyclist_gate_per_m: 0.08
    # Cyclist Mahalanobis gate in innovation standard deviations (0 = off).
    track_cyclist_gate_sigma: 5.0
    # Cyclist white-acceleration noise density of x and z (m^2/s^3).
    track_cyclist_q_pos: 0.8
    # Cyclist white-acceleration noise density of yaw (rad^2/s^3).
    track_cyclist_q_yaw: 2.0
    # Missed frames a tentative Cyclist track survives (0: dies at its first miss).
    track_cyclist_tentative_max_misses: 0
    # Cyclist track recovery (2nd association stage): min 2D IoU of a detection with a track's last box (0 = off).
    track_cyclist_recover_iou: 0.3
    # Factor on both Cyclist gates in the recovery stage and the duplicate test.
    track_cyclist_recover_gate_scale: 2.0
    # Cyclist depth outliers (3rd stage): min 2D IoU with a confirmed track's last box to match at any 3D distance, depth not used (0 = off).
    track_cyclist_outlier_iou: 0.5
    # Min 2D IoU of an unmatched Cyclist track's last box with a matched detection for it to be a duplicate (deleted; 0 = off).
    track_cyclist_merge_iou: 0.5
    # A Cyclist velocity within this many standard deviations of zero is published as zero (0 = off).
    track_cyclist_still_sigma: 2.0
    # A new Cyclist track whose box overlaps a live track's last box by this 2D IoU or more is contested (0 = off).
    track_cyclist_contested_iou: 0.3
    # Matched frames before a contested Cyclist track is confirmed.
    track_cyclist_contested_min_hits: 3
    # Cyclist tracks missed for more frames take no box-overlap match (recovery and depth-outlier stages).
    track_cyclist_box_max_misses: 5
    # Cyclist detections scored lower are not tracked (published without an id).
    track_cyclist_detection_min_score: 0.25
    # Cyclist association (1st stage): pairs whose left boxes overlap by less 2D IoU are not allowed (0 = off).
    track_cyclist_min_iou: 0.0
    # With the camera matrix, box overlaps use a Cyclist track's box carried to its predicted position once it has missed this many frames (0 = always).
    track_cyclist_predict_box_misses: 2
    # A deleted confirmed Cyclist track is remembered this long for re-identification, its id taken by a new track confirmed near its prediction (s; 0 = off).
    track_cyclist_reid_max_s: 3.0
    # Cyclist re-identification gate in innovation standard deviations of the two predicted positions.
    track_cyclist_reid_sigma: 5.0
