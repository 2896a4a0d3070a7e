# Parameters of uav_encoder/encoder_node (ros2 run uav_encoder encoder_node --ros-args
# --params-file config/encoder.yaml). Every key is a declared parameter (a typo fails).
# Thesis Table 4.3: 64x64 grayscale -> 2x2 code; online rule: each new batch of 4 images trains
# until MSE <= 0.005 or 30 epochs (Adam, lr 1e-3).
/**:
  ros__parameters:
    checkpoint: ''              # '' = the shipped uav_encoder/data/encoder_2x2.pt
    code_size: 2                # refuse a checkpoint with another code size (0 = accept any)
    mode: lockstep              # lockstep (reliable QoS) | realtime (best-effort sensors)
    pending_stamps: 10          # stamps waiting for their second image at most
    online_training: false      # thesis online rule in a worker thread (never blocks codes)
    online_batch_size: 4
    online_loss_threshold: 0.005
    online_max_epochs: 30
    online_lr: 0.001
    online_queue_batches: 2     # batches waiting for the trainer; later ones are dropped
    online_worker_nice: 10      # niceness of the training thread: inference wins the CPU
    save_checkpoint: ''         # with online training: write the weights here at shutdown
    torch_threads: 1
    log_period: 10.0            # [s wall] summary log line
