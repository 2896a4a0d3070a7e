# SC1, free environment (thesis 4.6.2 item 2): the arena alone; start on the grid of thesis
# 4.6.6, target 1 m above one of the bases B1-B7 (drawn by the world's RNG).
name: SC1
extends: arena
