# Recorder node parameters (ros2 run uav_bag recorder --ros-args --params-file config/recorder.yaml)
/**:
  ros__parameters:
    output_dir: ''            # '' = $UAV_WS/bags
    run_name: ''              # '' = run_YYYYmmdd_HHMMSS
    append: false             # true: continue an existing bag of the run with a new file
    include: ['']             # regexes (full match); empty = every topic
    exclude: ['']             # regexes never recorded, e.g. '/rosout'
    discovery_period_s: 0.1   # graph polling for new topics [s]
    queue_depth: 1000         # subscription depth [messages]
    take_period_s: 0.01       # take queued messages this often [s]; 0 = callback per message
    compression: zstd         # zstd (level 3) | lz4 | none (the mcap library's writer)
    chunk_size: 786432        # [bytes] rosbag2's default
    chunk_max_age_s: 1.0      # a SIGKILL loses at most this much [s]
    max_file_bytes: 0         # split size [bytes]; 0 = never
    max_file_duration_s: 0.0  # split span [s]; 0 = never
    fsync: false
