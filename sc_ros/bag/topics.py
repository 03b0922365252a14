"""Topic names and message types shared by the bag tools and the demo recording (no ROS import)."""

PRESETS = {
    "default": {"left_image": "/left/image_rect", "left_info": "/left/camera_info",
                "right_image": "/right/image_rect", "right_info": "/right/camera_info"},
    "kitti2bag": {"left_image": "/kitti/camera_color_left/image_raw",
                  "left_info": "/kitti/camera_color_left/camera_info",
                  "right_image": "/kitti/camera_color_right/image_raw",
                  "right_info": "/kitti/camera_color_right/camera_info"},
}
OUT_DET3D, OUT_MARKERS, OUT_DET2D = "/detections_3d", "/stereo_centernet/markers", "/stereo_centernet/detections_2d"
GT_TOPIC = "/ground_truth/detections_3d"
OUT_TRACKS = "/stereo_centernet/tracks"
ODOM_TOPIC = "/odom"   # nav_msgs/Odometry of the demo drives (make-demo --sequence); bag process reads it
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"
