# Statistics of one finished generation (fitness = paper eq. 11, metre-steps).
std_msgs/Header header
uint32 generation          # 0 = initial population
uint32 evaluations         # genomes evaluated so far in this run, this generation included
float64 best_fitness
float64 mean_fitness
float64 worst_fitness
float64 best_distance      # m, forward displacement of this generation's best fish at the end
float64 best_fitness_so_far
Genome best_genome         # this generation's best individual
uint32 diverged            # fish whose physics diverged (non-finite or runaway): worst fitness, run goes on
uint32 worker_faults       # episodes re-run on another worker because a worker died or hung
float64[] fitness          # every genome's fitness, in population order (empty in experiment trial bags)
float64[] distance         # every genome's distance, m, in population order (idem)
