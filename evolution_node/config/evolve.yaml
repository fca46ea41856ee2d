# Parameters for evolve.launch.xml: the paper's water run (the evolution node pushes the
# physics to the simulator and controller it drives). Keyed /**/NAME, so that they reach the
# nodes in whatever namespace the launch puts them (a plain `evolution:` key is /evolution only).
/**/evolution:
  ros__parameters:
    generations: 250
    population: 30
    seed: 1
    fluid_density: 998.2
    joints: 2
    drag_model: pressure
    substeps: 4
/**/fluid_sim:
  ros__parameters:
    step_timeout: 5.0
/**/ann_controller:
  ros__parameters:
    joints: 2
