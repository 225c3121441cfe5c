# The main job (make demo): the paper's Fig. 2 scenario in lockstep for 10 s of
# simulation time. Used together with flma.yaml:
#   bringup --ros-args --params-file config/flma.yaml --params-file config/demo.yaml
/**:
  ros__parameters:
    mode: lockstep
    duration: 10.0
