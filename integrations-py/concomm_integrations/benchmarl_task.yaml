# BenchMARL task mobile_sensing/mobile_sensing_v1 (concomm_integrations.benchmarl):
# keyword arguments of mobile_sensing.parallel_env. Every key the world
# knows may be set here (see `concomm keys`, world section); BenchMARL's
# episode length is the world's episode_steps.
scenario: paper
episode_steps: 200
