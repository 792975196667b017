# Parameters of the eva_ros predictor, each at its default, with what it does.
# Generated from the declarations (PredictorConfig, eva_ros/runtime/engine.py) by
# tools/write_params_yaml.py: edit those and rerun it, not this file. Copy it to change it:
#   ros2 run eva_ros predictor --ros-args --params-file my_predictor.yaml
#   ros2 launch eva_ros predictor.launch.py params_file:=my_predictor.yaml
# '/**' matches the node under any name and namespace. use_sim_time, rclpy's own
# parameter, is not here: the launch files set it (use_sim_time:=true).
/**:
  ros__parameters:
    # checkpoint (.pt) or ONNX file, or a shipped model: evs, evs-int8, rgb, fusion, fusion-int8, track-evs, track-fusion
    model: "track-evs"
    # inference backend (auto: the fastest on a start-up probe of ONNX Runtime and OpenVINO, those installed, a lower precision (bf16) only within 1% of f32; torch if neither is. openvino: at the CPU's default precision, bf16 with AMX or AVX-512 BF16; openvino-f32: at f32); one of auto, onnxruntime, openvino, openvino-f32, torch
    backend: "auto"
    # inference threads; in [1, 64]
    threads: 1
    # window length; other values must equal the model's; 0 (the model's) or in [1, 1000] ms
    window_ms: 0.0
    # windows per sample (1: 50 Hz model, 2: 25 Hz); other values must equal the model's; 0 (the model's) or in [1, 2]
    windows_stacked: 0
    # oldest RGB frame (before the window end) paired with a window that has none inside (as the dataset); 0 (the model's: 20 with wait, as trained with latest) or in [0.001, 10000] ms
    max_image_age_ms: 0.0
    # RGB frames stamped further than this from the newest window end (ahead or behind) are dropped (counted); at least max_image_age_ms; in [20, 3600000] ms
    max_image_skew_ms: 1000.0
    # how a window gets its RGB frame: wait = the frame exposed inside it, waiting up to image_wait_ms past its end for it (adds the camera delay); latest = at once when it closes, the newest frame received (normally the previous one); model = as the model was trained; one of model, wait, latest
    image_pairing: "model"
    # how long past its end a window waits for its frame (image_pairing wait); in [0, 10000] ms
    image_wait_ms: 30.0
    # no frame for a window: zeros = predict with a zero image, skip = no prediction; one of skip, zeros
    missing_image_policy: "zeros"
    # RGB frames as sensor_msgs/Image on camera/image_raw (raw) or as sensor_msgs/CompressedImage, JPEG or PNG, on camera/image_raw/compressed (compressed, as image_transport publishes them); image models only; one of raw, compressed
    image_transport: "raw"
    # larger RGB frames (width x height; compressed: by their header) are dropped before any conversion (counted); default 2^23, a little above the IMX219 (3280 x 2464); in [1, 2147483648] px
    max_image_pixels: 8388608
    # a window with no later event closes this long after its end (ROS clock; a quiet scene); in [0, 10000] ms
    max_window_wait_ms: 10.0
    # no event packet for this long: the stream stopped (unplugged, bag ended), no more windows until packets come back; less than max_window_wait_ms + 100; in [0, 10000] ms
    stream_timeout_ms: 50.0
    # frame_id of the outputs (REP 103: x forward, y left, z up)
    drone_frame: "base_link"
    # publish ~/marker for RViz
    publish_marker: false
    # publish ~/debug_image (sensor_msgs/Image, rgb8, at most 10 Hz) for rqt_image_view: the event frame, the RGB frame (image models), the detected ball and the prediction of the latest window
    publish_debug_image: false
    # event packets buffered (DDS queue and worker queue, each; ~1 s); oldest dropped when full; in [1, 100000]
    event_queue: 1000
    # frames buffered for the worker; oldest dropped when full; in [1, 1000]
    image_queue: 4
    # run the model once before each window closes, its output unused, so that the window's own inference finds its weights and code in the caches (on a machine idle between windows the first call after ~20 ms takes 2-4x as long): it starts this long plus the longest recent pre-warm before the end, in sensor time; costs one more inference per window; 0 = never (e.g. 1); in [0, 20] ms
    prewarm_ms: 0.0
    # closed windows waiting for inference (8: 160 ms); older ones dropped (counted); in [1, 1000]
    pending_windows: 8
    # a window's detection goes to the tracker when the detector's visibility probability is at least this (tracker models); in [0, 1]
    detect_threshold: 0.5
    # factor on the detector's standard deviations of the ball centre and radius (tracker models; > 1 trusts it less; with refine_events, on those of the refinement); in [0.01, 100]
    detect_sigma_scale: 1.0
    # measure each detection again on the window's events at full sensor resolution (eva_ros.track.refine; tracker models): the detector's 80 x 80 view gives a radius 15-19 % off, the refinement's circle through the ball's edge 2 % (median)
    refine_events: true
    # longest time a track goes on without a detection (tracker models); in [0.02, 10] s
    max_coast_s: 1.0
    # probability that a new track's ball is still in the thrower's hand (tracker models): during the wind-up the track's state is in_hand, with no prediction, until free flight is the likelier; 0: every track is free flight from its first detection; in [0, 0.99]
    hand_prior: 0.8
    # the thrower's aim (tracker models): once per track, at the first detection with free flight the likelier and the flight approaching, its crossing of the drone's plane is taken as measured at the drone origin with this standard deviation in y and z (a thrown object is aimed at the drone); 0: off; in [0, 100] m
    aim_std_m: 0.75
    # event sensor width (tracker models; must equal the detector's); in [1, 2048] px
    camera_width: 320
    # event sensor height (tracker models; must equal the detector's); in [1, 2048] px
    camera_height: 320
    # event camera focal length along u (tracker models; default: the simulated camera, 70 deg); in [1, 100000] px
    camera_fx: 228.50368107873834
    # event camera focal length along v (tracker models); in [1, 100000] px
    camera_fy: 228.50368107873834
    # event camera principal point u, pixel centres at integers (tracker models); in [-0.5, 2047.5] px
    camera_cx: 159.5
    # event camera principal point v (tracker models); in [-0.5, 2047.5] px
    camera_cy: 159.5
    # event camera position in drone_frame, x (forward; tracker models; optical axis along x); in [-10, 10] m
    camera_x: 0.06
    # event camera position in drone_frame, y (left; tracker models); in [-10, 10] m
    camera_y: 0.025
    # event camera position in drone_frame, z (up; tracker models); in [-10, 10] m
    camera_z: 0.02
    # where the tracker's event camera comes from: auto = the intrinsics of event_camera/camera_info (sensor_msgs/CameraInfo) and the mounting of tf_static (drone_frame to its optical frame) once published, the camera_* parameters until then and for what is not; parameters = the camera_* parameters only (tracker models); one of auto, parameters
    camera_geometry: "auto"
