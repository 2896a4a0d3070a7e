# A physically consistent AR.Drone 2.0 (the reference code's actuation constants): real mass and inertia, arm
# 0.178 m. Eq. 4.1 is itself one AR.Drone 2.0 motor's identified curve, so it is kept: with
# 0.48 kg it hovers at PWM ~55, as the real vehicle does.
name: ardrone2
mass: 0.48                                  # [kg]
inertia: [3.4e-3, 4.0e-3, 6.9e-3]           # [kg m^2] diagonal, base_link FLU
arm_length: 0.178                           # [m]
thrust_coeffs: [1.5618e-4, 1.0395e-2, 0.13894]  # [N] per rotor, eq. 4.1
# Reaction torque: drag-to-thrust ratio ~0.016 m at hover (typical of 8" propellers), i.e.
# 0.016 * 1.18 N / 55 PWM; eq. 4.1's 0.001 N m/pwm would be ~5x that ratio on this airframe.
yaw_torque_coeff: 3.4e-4                    # [N m per pwm]
yaw_signs: [-1, 1, -1, 1]
motor_time_constant: 0.03                   # [s] used only with motor_lag=True (assumption)
# Collision hull: a box 0.452 x 0.452 m (the AR.Drone 2.0 outdoor hull footprint, covers the
# propellers). A box, not a cylinder: PyBullet ray casts against a cylinder cost ~3x more.
hull_half_extents: [0.226, 0.226, 0.05]   # [m] base_link FLU
