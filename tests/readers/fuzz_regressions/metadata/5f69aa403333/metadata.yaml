rosbag2_bagfile_information:
  version: 6
  storageered_qos_identifier: mcap
  duration:
    nanoseconds: 151137181
  starting_time:
    nanoseconds_since_epoch: 1586406456763032325
  message_count: 7
  topics_with_message_count:
    - topic_metadata:
        name: /array_topic
        type: test_msgs/msg/Arrays
        serialization_format: wrong_format
        offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 1\n  durability: