"""PyBullet quadrotor world (thesis airframe, ten ultrasonic rangers, two cameras, scenarios SC0-SC3) and the simulator node of the uav_rl topic contract."""
