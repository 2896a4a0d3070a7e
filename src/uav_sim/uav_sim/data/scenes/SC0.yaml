# SC0, empty environment (thesis 4.6.2 item 1, the scene of [75]): target fixed at (0, 0, 1.7),
# start grid of the reference code ("Discretized Uniform"). Bases and rods of the arena stay (thesis:
# "all scenes have 7 bases"), away from the start grid.
name: SC0
extends: arena
start_grid:
  x: [-1.5, 1.5, 7]
  y: [-1.5, 1.5, 7]
  z: [1.2, 2.2, 11]
  angles: [-0.785, 0.785, 11]
fixed_start: {position: [0.0, 0.0, 1.7], rpy: [0.0, 0.0, 0.0]}
target: {position: [0.0, 0.0, 1.7]}
