# The arena shared by every scenario (thesis 4.6.2): floor, four corner rods that set the flight
# limit, seven landing/takeoff bases B1-B7. Not a scenario by itself; SC0..SC3 extend it.
# The thesis gives only the start grid (4.6.6): x in [-3.0, 5.85], y in [-2.125, 6.875],
# z in [1, 2.5]; the flight limit is that box grown by 0.5 m in x, y (rods) and up to 3.5 m.
name: arena
flight_limit: {xmin: -3.5, xmax: 6.35, ymin: -2.625, ymax: 7.375, zmin: 0.0, zmax: 3.5}
start_grid:
  x: [-3.0, 5.85, 7]
  y: [-2.125, 6.875, 7]
  z: [1.0, 2.5, 5]
  angles: [-0.785, 0.785, 11]
fixed_start: {position: [-0.05, 0.88, 1.75], rpy: [0.0, 0.0, 0.0]}
target: {bases: [B1, B2, B3, B4, B5, B6, B7], height: 1.0}
bodies:
  - {name: floor, shape: plane, half_extents: [12.0, 12.0, 0.05], position: [1.425, 2.375, -0.05],
     color: [0.55, 0.55, 0.5], texture: floor_checker.png}
  - {name: corner1, shape: cylinder, radius: 0.05, length: 3.5, position: [-3.5, -2.625, 1.75],
     color: [0.9, 0.9, 0.1]}
  - {name: corner2, shape: cylinder, radius: 0.05, length: 3.5, position: [6.35, -2.625, 1.75],
     color: [0.9, 0.9, 0.1]}
  - {name: corner3, shape: cylinder, radius: 0.05, length: 3.5, position: [6.35, 7.375, 1.75],
     color: [0.9, 0.9, 0.1]}
  - {name: corner4, shape: cylinder, radius: 0.05, length: 3.5, position: [-3.5, 7.375, 1.75],
     color: [0.9, 0.9, 0.1]}
  - {name: B1, shape: box, half_extents: [0.4, 0.4, 0.15], position: [-2.5, 6.3, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B2, shape: box, half_extents: [0.4, 0.4, 0.15], position: [1.4, 6.3, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B3, shape: box, half_extents: [0.4, 0.4, 0.15], position: [5.3, 6.3, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B4, shape: box, half_extents: [0.4, 0.4, 0.15], position: [5.3, 2.4, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B5, shape: box, half_extents: [0.4, 0.4, 0.15], position: [5.3, -1.6, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B6, shape: box, half_extents: [0.4, 0.4, 0.15], position: [2.5, 3.5, 0.15],
     color: [0.1, 0.3, 0.8]}
  - {name: B7, shape: box, half_extents: [0.4, 0.4, 0.15], position: [-2.5, 3.0, 0.15],
     color: [0.1, 0.3, 0.8]}
