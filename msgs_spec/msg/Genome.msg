# One controller genome (see controller_node/genome.py for the layout).
# values = all network weights (input->hidden rows, then hidden->output rows),
# then alpha, then beta: length (2n+1)^2 + (2n+1)*n + 2 for n joints.
uint32 joints       # number of hinge actuators n the genome was made for
float64[] values
