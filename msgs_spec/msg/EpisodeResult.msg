# Result of one batched episode: fish k of the batch has fitness[k] and distance[k].
uint32 episode_id
uint32 steps               # simulator steps actually taken
float64[] fitness          # paper eq. 11: sum over t of x(t), m
float64[] distance         # m, x at the last step
bool[] diverged            # fish whose physics diverged (their fitness and distance are NaN)
uint64 simulator           # the simulator's instance id (drawn at its start)
uint64[] controllers       # every controller instance whose joint commands for this episode arrived
