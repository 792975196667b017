rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    eva_ros.scenario: '{"derived":{"contact":null,"event_count":89192,"frames":33,"label_rule":"plane","rgb_exposure_s":0.011130793470027933},"generator":"eva_ros.sim
      0.1.0","scenario":{"ball":{"buoyancy":true,"diameter":0.15,"drag_coefficient":0.499185269645795,"mass":0.065},"ball_look":{"albedo_rgb":[0.6471041735517873,0.46257589116428227,0.37866771530077764],"emissive_ir":0.7188058780679838},"barrier":null,"config":{"barrier":false,"event_hfov_deg":70.0,"image_transport":"compressed","inside_share":0.34,"max_duration":null,"miss_share":0.33,"packet_us":1000,"post_collision":0.04,"rgb":true,"rgb_encoding":"rgb8","rgb_hfov_deg":62.2,"vicon_hz":200.0},"drone_position":[-0.033039691789294556,0.13382488467557263,1.0115514305772566],"event_camera":{"cx":159.5,"cy":159.5,"frame_id":"event_camera_optical_frame","fx":228.50368107873834,"fy":228.50368107873834,"height":320,"name":"event_camera","position":[0.06162188379597821,0.027022561237273,0.01710727732097879],"rpy":[0.005434688003410998,0.004138502028446449,0.007389992307699958],"width":320},"event_sensor":{"blur_px":1.7356458890385782,"clock_start_us":9559940,"cutoff_hz":993.0415589789762,"hot_pixels":1,"hot_rate_hz":34.0525347908511,"leak_rate_hz":0.017699218275051554,"log_eps":0.001,"packet_jitter_us":42.829993436085935,"packet_latency_us":575.6367996932447,"refractory_us":244.33779731477,"shot_on_fraction":0.35294719348850667,"shot_rate_hz":0.5738130875761803,"threshold_noise":0.00697568678754215,"threshold_off":0.292716865505913,"threshold_on":0.292792690850952,"threshold_sigma":0.04414481163927171},"host_start_ns":1725948660000000000,"reflections_event":[],"reflections_rgb":[],"rgb_camera":{"cx":319.5,"cy":239.5,"frame_id":"camera_optical_frame","fx":530.4700621609793,"fy":530.4700621609793,"height":480,"name":"camera","position":[0.06327413998769353,-0.025133583771233647,0.0184207396879952],"rpy":[-0.0012825504483072558,0.003175887600157435,-0.00020219048706286233],"width":640},"rgb_sensor":{"blur_px":1.8682292026682827,"fps":50.0,"full_well":19122.83775629272,"max_exposure":0.01582887502128435,"phase":0.01264524858166611,"read_noise":0.006569970090296838,"stamp_jitter":0.0002102764197909882,"target_level":0.4457646935876284},"room":{"ambient":0.43065457460384005,"back":-1.9640243374766995,"ceiling_rgb":[0.7694626947643967,0.7786804191364601,0.7780662264598257],"floor_rgb":[0.279291006227689,0.20687384998999755,0.20054430543177246],"front":4.103715825671553,"height":3.0229895225440915,"left":3.119020030349303,"lights":[{"position":[-0.11228508195041875,2.5570573841875532,2.9729895225440917],"power":3.8304121947721796}],"right":-2.7393467716705358,"texture_contrast":0.3174253388279342,"texture_seed":985289461,"tile":0.5850172173948405,"tint":[1.0049201710334779,1.0,1.031369502518403],"wall_rgb":[0.5248864598342283,0.5379736567028908,0.5061017460501439]},"seed":2527691789236781457,"t_end":0.6659890242845854,"t_start":0.0,"throw":{"category":"miss","elevation":0.05162162640893624,"flight_length":2.0021549284661533,"flight_time":0.3361247263376298,"launch_velocity":[-5.79573983779858,-2.884226276550297,0.9842915697293634],"release":[1.7924664716401724,-0.1713966665571628,-0.2296078441960978],"speed":5.956583290617642,"t_hold":0.09540855882670442,"t_wind":0.1944557391202511,"target":[0.0,-1.0634102906835763,-0.4329865508907649]},"transmission":1.0,"version":1,"vibration":null,"vicon_noise":0.00014097895047653989},"seed":2527691789236781457}'
    eva_ros.seed: '2527691789236781457'
  duration:
    nanoseconds: 673237690
  files:
  - duration:
      nanoseconds: 673237690
    message_count: 1003
    path: throw_002.mcap
    starting_time:
      nanoseconds_since_epoch: 1725948660000000000
  message_count: 1003
  relative_file_paths:
  - throw_002.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1725948660000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 666
    topic_metadata:
      name: /event_camera/events
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: event_camera_msgs/msg/EventPacket
      type_description_hash: 
        RIHS01_d6fa176260b1f37e5a40845305315e150a0f18191241eb64f407442aa29844aa
  - message_count: 1
    topic_metadata:
      name: /event_camera/camera_info
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/CameraInfo
      type_description_hash: 
        RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
  - message_count: 33
    topic_metadata:
      name: /camera/image_raw/compressed
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  - message_count: 33
    topic_metadata:
      name: /camera/camera_info
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/CameraInfo
      type_description_hash: 
        RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
  - message_count: 134
    topic_metadata:
      name: /vicon/ball
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 134
    topic_metadata:
      name: /vicon/drone
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 1
    topic_metadata:
      name: /tf_static
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  - message_count: 1
    topic_metadata:
      name: /eva/scenario
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
