# Joint angle targets for every fish of a batch: the controller's answer to one joint state.
# The simulator takes a command only if it answers the state it is waiting for (same episode,
# same step, same stamp); any other (stale, or from another publisher) is refused with a warning.
std_msgs/Header header     # stamp = the answered joint state's stamp (the run's sim timeline); frame "world"
uint32 episode             # the episode the genomes were set for (SetGenomes.episode_id = RunEpisode episode_id)
uint32 step                # the answered state's step within its episode (0 = the start pose)
uint32 fish                # fish in the batch
uint32 joints              # joints per fish
uint64 sender              # the answering controller's instance id (drawn at its start; 0 = none, e.g. a bag's re-simulation)
float64[] targets          # rad, fish-major: fish k, joint i at k * joints + i
