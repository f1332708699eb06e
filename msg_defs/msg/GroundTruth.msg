# Simulation ground truth, published by hw_bridge in simulation: the mujoco driver, or the udp
# driver with a simulated driver (bezier_leap_driver_sim). A real driver has none.
std_msgs/Header header
float64[7] q                # (x_com [m], z_com [m], q_tor, q_F1, q_F2, q_H1, q_H2 [rad]), CoM base
float64[7] dq               # [m/s, rad/s]
float64[2] torso_position   # [m] torso link center (x, z)
float64[2] grf_front        # [N] contact force on the front foot (x, z), ground on robot
float64[2] grf_hind         # [N] contact force on the hind foot (x, z)
bool contact_front
bool contact_hind
bool body_contact           # true if any link other than the feet touches the ground (a fall)
