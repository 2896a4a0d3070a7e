# SC2, fixed obstacles (thesis 4.6.2 item 3): pipes and boxes between the start area and the
# bases. Layout is ours (the thesis shows it only in Fig. 4.7). Starts that would overlap an
# obstacle are redrawn by the world.
name: SC2
extends: SC1
bodies:
  - {name: pipe_1, shape: cylinder, radius: 0.1, length: 4.0, position: [3.6, 3.2, 1.6],
     rpy: [1.5708, 0.0, 0.0], color: [0.7, 0.35, 0.1]}
  - {name: pipe_2, shape: cylinder, radius: 0.1, length: 4.0, position: [0.0, 4.6, 2.1],
     rpy: [0.0, 1.5708, 0.0], color: [0.7, 0.35, 0.1]}
  - {name: pipe_3, shape: cylinder, radius: 0.12, length: 3.0, position: [0.7, 2.9, 1.5],
     color: [0.7, 0.35, 0.1]}
  - {name: pipe_4, shape: cylinder, radius: 0.12, length: 3.0, position: [-0.8, 1.6, 1.5],
     color: [0.7, 0.35, 0.1]}
  - {name: box_1, shape: box, half_extents: [0.5, 0.5, 0.5], position: [1.0, -1.3, 0.5],
     color: [0.2, 0.6, 0.2]}
  - {name: box_2, shape: box, half_extents: [0.3, 1.0, 0.6], position: [4.2, 5.0, 0.6],
     color: [0.2, 0.6, 0.2]}
  - {name: box_3, shape: box, half_extents: [0.6, 0.4, 0.4], position: [-2.0, -0.9, 0.4],
     color: [0.2, 0.6, 0.2]}
