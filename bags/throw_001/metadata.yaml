rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    eva_ros.scenario: '{"derived":{"contact":null,"event_count":134623,"frames":31,"label_rule":"plane","rgb_exposure_s":0.006658324370672579},"generator":"eva_ros.sim
      0.1.0","scenario":{"ball":{"buoyancy":true,"diameter":0.15,"drag_coefficient":0.5240554753817845,"mass":0.065},"ball_look":{"albedo_rgb":[0.5269052453283725,0.6149527053063726,0.6791029865473122],"emissive_ir":2.839600981239483},"barrier":null,"config":{"barrier":false,"event_hfov_deg":70.0,"image_transport":"compressed","inside_share":0.34,"max_duration":null,"miss_share":0.33,"packet_us":1000,"post_collision":0.04,"rgb":true,"rgb_encoding":"rgb8","rgb_hfov_deg":62.2,"vicon_hz":200.0},"drone_position":[0.4520621768042946,0.4441498291617767,1.062049301067281],"event_camera":{"cx":159.5,"cy":159.5,"frame_id":"event_camera_optical_frame","fx":228.50368107873834,"fy":228.50368107873834,"height":320,"name":"event_camera","position":[0.0589345352986625,0.025494277039093148,0.017859309234322156],"rpy":[0.0053500310794252146,-0.0022112060494929916,-0.02022200814952622],"width":320},"event_sensor":{"blur_px":1.1976806549086256,"clock_start_us":248181,"cutoff_hz":962.9695493827396,"hot_pixels":6,"hot_rate_hz":22.555429851651706,"leak_rate_hz":0.09093057386253198,"log_eps":0.001,"packet_jitter_us":66.16231871161978,"packet_latency_us":310.9074995866407,"refractory_us":136.60226510972254,"shot_on_fraction":0.43065169163037553,"shot_rate_hz":0.03711322413705794,"threshold_noise":0.00897469797595785,"threshold_off":0.2950925694923654,"threshold_on":0.2202166428912296,"threshold_sigma":0.024167882617429276},"host_start_ns":1727761114000000000,"reflections_event":[],"reflections_rgb":[],"rgb_camera":{"cx":319.5,"cy":239.5,"frame_id":"camera_optical_frame","fx":530.4700621609793,"fy":530.4700621609793,"height":480,"name":"camera","position":[0.058293658187037446,-0.023536875551400212,0.019425209567422975],"rpy":[0.008309771534750723,-0.012843021208039391,0.007858733972284145],"width":640},"rgb_sensor":{"blur_px":1.6470908546869827,"fps":50.0,"full_well":16013.032026704961,"max_exposure":0.014348734169562005,"phase":0.002256067518974889,"read_noise":0.005522776750623112,"stamp_jitter":0.00013922670557278978,"target_level":0.4093381679538834},"room":{"ambient":0.14306245744166024,"back":-1.6581680703199848,"ceiling_rgb":[0.6170177842475946,0.6147324790412886,0.6816715963661868],"floor_rgb":[0.375144169952865,0.46748171548453965,0.4504055241784974],"front":4.779613139172883,"height":3.3318013266067465,"left":3.5964812338542913,"lights":[{"position":[0.2467071971446544,2.247196236245273,3.2818013266067467],"power":2.5652083764338256},{"position":[0.9667505667319837,2.2500006109023163,3.2818013266067467],"power":6.776038191000598},{"position":[0.8052374628849363,1.0813184512461556,3.2818013266067467],"power":5.954950606440467}],"right":-2.3379569206704156,"texture_contrast":0.5995987686648561,"texture_seed":194571591,"tile":0.38271347985187254,"tint":[0.934997218988511,1.0,0.8852590582673543],"wall_rgb":[0.5502105826079191,0.49485198447351386,0.42364013075880125]},"seed":6466618288077203436,"t_end":0.623279850825677,"t_start":0.0,"throw":{"category":"outside","elevation":0.05820914124741178,"flight_length":1.3123693714130167,"flight_time":0.33140863412061167,"launch_velocity":[-4.03480024306219,1.175115092124653,2.160118396592686],"release":[1.260017342353063,0.07062391919751676,-0.48328474130365584],"speed":3.9599733872214014,"t_hold":0.05787851176219749,"t_wind":0.19399270494286786,"target":[0.0,0.43759757491754336,-0.3104783505999582]},"transmission":1.0,"version":1,"vibration":null,"vicon_noise":0.00016996699453732605},"seed":6466618288077203436}'
    eva_ros.seed: '6466618288077203436'
  duration:
    nanoseconds: 624653865
  files:
  - duration:
      nanoseconds: 624653865
    message_count: 939
    path: throw_001.mcap
    starting_time:
      nanoseconds_since_epoch: 1727761114000000000
  message_count: 939
  relative_file_paths:
  - throw_001.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1727761114000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 624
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
  - message_count: 31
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
  - message_count: 31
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
  - message_count: 125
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
  - message_count: 125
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
