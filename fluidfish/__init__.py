"""Plumbing shared by the three node packages, a leaf (it imports none of them): parameter
declaration (`params`, pure), the ROS node shell (`node`: declaring, reading, running; the only
rclpy here), the lockstep's CDR codec (`cdr`), the run's timeline (`timeline`), a process's
signals and life (`lifecycle`), ROS domains claimed per process (`domain`), node processes
started together (`process`) and packages that import on first use (`lazy`)."""
