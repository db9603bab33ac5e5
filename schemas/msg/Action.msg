# cassette_msgs/msg/Action: the policy's action, the PD position targets for Cassie's 10 motors
# (rad), the same values a dataset stores as the action. Order per leg: hip roll, hip yaw,
# hip pitch, knee, foot; left leg first.
std_msgs/Header header
float64[] pd_targets  # 10 values
