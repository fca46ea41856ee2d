# Fluid force terms on every body of every fish, in the world frame, at the body's centre of mass.
# body_names[i] names fish and body ("fish3/body1"); the arrays are aligned with it.
std_msgs/Header header
string[] body_names
geometry_msgs/Vector3[] buoyancy      # N
geometry_msgs/Vector3[] drag          # N, net drag force
geometry_msgs/Vector3[] drag_torque   # N m, about the centre of mass (faces model; zero for paper)
