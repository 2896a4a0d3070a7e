# Four motor PWM commands for one control period.
#
# Motor order (body frame base_link, FLU, REP 103; x forward, y left, z up), seen from above:
#   1 front-left  (+x, +y)  spins so its reaction torque is -0.001 pwm N m about +z
#   2 front-right (+x, -y)  reaction torque +0.001 pwm N m about +z
#   3 rear-right  (-x, -y)  reaction torque -0.001 pwm N m about +z
#   4 rear-left   (-x, +y)  reaction torque +0.001 pwm N m about +z
# (diagonal pairs 1/3 and 2/4 spin the same way, as in the thesis, Fig. 4.4).

uint8 MESSAGE_VERSION=1
uint8 MOTOR_COUNT=4
float32 PWM_MIN=0.0
float32 PWM_MAX=100.0

# stamp = header.stamp of the observation this command answers [sim time]; frame_id base_link
std_msgs/Header header
# PWM duty per motor, order above [%] [@range 0, 100]. Finite values outside are clipped and
# counted by the sim; NaN or inf is rejected and the world does not advance on it.
float32[4] pwm
