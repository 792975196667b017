rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    eva_ros.scenario: '{"derived":{"contact":null,"event_count":257188,"frames":34,"label_rule":"plane","rgb_exposure_s":0.00478061718479845},"generator":"eva_ros.sim
      0.1.0","scenario":{"ball":{"buoyancy":true,"diameter":0.15,"drag_coefficient":0.5491990443526891,"mass":0.065},"ball_look":{"albedo_rgb":[0.9573983010016368,0.25276349465872416,0.7891233717412576],"emissive_ir":2.8338252906019665},"barrier":null,"config":{"barrier":false,"event_hfov_deg":70.0,"image_transport":"compressed","inside_share":0.34,"max_duration":null,"miss_share":0.33,"packet_us":1000,"post_collision":0.04,"rgb":true,"rgb_encoding":"rgb8","rgb_hfov_deg":62.2,"vicon_hz":200.0},"drone_position":[-0.05130355836949185,0.09039865344270037,1.1583575950467455],"event_camera":{"cx":159.5,"cy":159.5,"frame_id":"event_camera_optical_frame","fx":228.50368107873834,"fy":228.50368107873834,"height":320,"name":"event_camera","position":[0.06005522263619144,0.025473401079351952,0.02202891610979247],"rpy":[0.008156139806587881,0.009319834496712281,9.552054100810815e-05],"width":320},"event_sensor":{"blur_px":1.9766459662603897,"clock_start_us":7050870,"cutoff_hz":391.24712689317136,"hot_pixels":0,"hot_rate_hz":148.00488849109405,"leak_rate_hz":0.017295503560044893,"log_eps":0.001,"packet_jitter_us":81.78254136992027,"packet_latency_us":772.1809858924097,"refractory_us":91.73650435298765,"shot_on_fraction":0.38891364685174,"shot_rate_hz":0.7885926748935477,"threshold_noise":0.015100270962144613,"threshold_off":0.28568184092242194,"threshold_on":0.2959959064269071,"threshold_sigma":0.02435428524708595},"host_start_ns":1717830431000000000,"reflections_event":[],"reflections_rgb":[],"rgb_camera":{"cx":319.5,"cy":239.5,"frame_id":"camera_optical_frame","fx":530.4700621609793,"fy":530.4700621609793,"height":480,"name":"camera","position":[0.06144697331521734,-0.026478309575321178,0.024171785811753405],"rpy":[0.0014923326248020335,-0.00688303521396817,0.01027253223866733],"width":640},"rgb_sensor":{"blur_px":1.4190176172859634,"fps":50.0,"full_well":13249.730687747062,"max_exposure":0.00981106518915594,"phase":0.011857368310100093,"read_noise":0.002807756011952126,"stamp_jitter":0.0001570702186211736,"target_level":0.4417304584886719},"room":{"ambient":0.3616161564284752,"back":-2.638409501518364,"ceiling_rgb":[0.6892808390989866,0.6832887884301533,0.6701445611953173],"floor_rgb":[0.3023243726877639,0.19568966280054312,0.13064178299936202],"front":6.874867131641404,"height":2.9583575950467456,"left":3.866339650592629,"lights":[{"position":[5.450219736966384,2.6217187395003663,2.9083575950467457],"power":5.925231872289556},{"position":[4.660662750267536,-1.7640982492087474,2.9083575950467457],"power":4.275267987955528}],"right":-3.258767268326297,"texture_contrast":0.3458807532458786,"texture_seed":112558822,"tile":0.5632909550888542,"tint":[0.9762788091641095,1.0,0.8733745497383101],"wall_rgb":[0.31780374349401613,0.30841421530448765,0.28893326637255395]},"seed":9040175932500987938,"t_end":0.6810433737983337,"t_start":0.0,"throw":{"category":"inside","elevation":0.040107920210337045,"flight_length":1.9769859196429853,"flight_time":0.3711995874966513,"launch_velocity":[-5.5184054119555155,1.9473491815301849,2.800182700893624],"release":[1.8643128900954764,-0.49166924558136027,-0.5697643338806954],"speed":5.325937814143773,"t_hold":0.08968836228147753,"t_wind":0.1801554240202049,"target":[0.0,0.166214311205456,-0.23982711411973373]},"transmission":1.0,"version":1,"vibration":null,"vicon_noise":0.00023153752246069605},"seed":9040175932500987938}'
    eva_ros.seed: '9040175932500987938'
  duration:
    nanoseconds: 686493960
  files:
  - duration:
      nanoseconds: 686493960
    message_count: 1027
    path: throw_000.mcap
    starting_time:
      nanoseconds_since_epoch: 1717830431000000000
  message_count: 1027
  relative_file_paths:
  - throw_000.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1717830431000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 682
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
  - message_count: 34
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
  - message_count: 34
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
  - message_count: 137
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
  - message_count: 137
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
