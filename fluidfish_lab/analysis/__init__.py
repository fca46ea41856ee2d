"""What the runs show: the paper's figures from bags, the replication statistics and figures, joint
rhythm, and the hand-designed sine-gait baseline."""
