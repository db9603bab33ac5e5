# cassette_msgs/msg/Command: the walking command given to the policy at this time.
std_msgs/Header header
float64 speed      # forward speed in the heading frame, m/s
float64 turn_rate  # yaw rate, rad/s (positive turns left)
