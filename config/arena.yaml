# The arena (SPEC §2): rectangles [x_min, x_max, y_min, y_max] in m, shoulder at the origin.
# Links are capsules of radius link_radius. The simulator's contact test and the markers it
# draws both come from this file.
/**:
  ros__parameters:
    arena:
      obstacles: [support_structure, striped_obstacle]
      support_structure: [1.0, 1.3, -3.4, -0.5]
      striped_obstacle: [-3.2, -2.0, -0.5, 0.5]
      link_radius: 0.05                      # m
      self_contact: true                     # links 1 and 3 may not touch
