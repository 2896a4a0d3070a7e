# SC3, mobile obstacles (thesis 4.6.2 item 4): SC2 plus six walking people. Each person is one
# kinematic capsule (radius, total height) moved along a closed path at walking speed; the start
# phase along the path is drawn from the world's RNG at reset, so motion is deterministic from
# the seed. (Articulated humanoid URDFs cost ~100x more per step.)
name: SC3
extends: SC2
people:
  - {name: person_1, radius: 0.2, height: 1.75, speed: 1.3,
     path: [[-1.0, -2.0], [0.2, -2.0], [0.2, 0.3], [-1.0, 0.3]]}
  - {name: person_2, radius: 0.2, height: 1.70, speed: 1.2,
     path: [[-3.2, 1.8], [-3.2, 5.6], [-1.6, 5.6], [-1.6, 1.8]]}
  - {name: person_3, radius: 0.2, height: 1.80, speed: 1.4,
     path: [[1.8, 0.9], [5.5, 0.9], [5.5, -0.5], [1.8, -0.5]]}
  - {name: person_4, radius: 0.2, height: 1.65, speed: 1.1,
     path: [[-0.3, 3.4], [1.8, 3.4], [1.8, 5.6], [-0.3, 5.6]]}
  - {name: person_5, radius: 0.2, height: 1.75, speed: 1.3,
     path: [[4.8, 3.2], [5.7, 3.2], [5.7, 5.6], [4.8, 5.6]]}
  - {name: person_6, radius: 0.2, height: 1.70, speed: 1.25,
     path: [[0.2, 0.9], [1.9, 2.2]]}
