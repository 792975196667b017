# eva_ros_msgs/msg/CollisionEstimate: the ball tracker's state and uncertainty for one
# event window, published by the predictor on ~/collision_estimate. The field order and
# types fix the CDR layout and the RIHS01 type hash (tested); change them only with a
# new hash in eva_ros/bag/types.py. Values that do not exist (states NO_BALL and
# IN_HAND) are NaN, never 0: a point of (0, 0, 0) would read as a ball hitting the drone's centre.
std_msgs/Header header          # stamp: ROS time of the window's end, the same stamp as ~/collision_point; frame_id: drone frame (base_link)

uint8 NO_BALL=0                 # no track: point, covariance, TTC and its std are NaN
uint8 TRACKING=1                # this window's prediction updated the track
uint8 COASTING=2                # no usable prediction in this window: the track is propagated, its uncertainty grows
uint8 IN_HAND=3                 # a track whose ball is still in the thrower's hand (the wind-up, not yet free flight): no collision yet, point, covariance, TTC and its std are NaN
uint8 state                     # one of the four above

uint8 NO_POINT=0                # no point (states NO_BALL and IN_HAND)
uint8 CROSSING=1                # point is where the predicted flight crosses the drone's plane: x = 0
uint8 CLOSEST_APPROACH=2        # the predicted flight does not cross the plane within the tracker's horizon (a ball receding, a slow lob, one flying past): point is its closest approach to the drone origin, x > 0 in front of the drone
uint8 kind                      # one of the three above: what point is

geometry_msgs/Point point       # collision point estimate in frame_id, m, REP 103: x = 0 for CROSSING (the plane of the drone), the closest approach's x for CLOSEST_APPROACH, y left, z up
float64[4] point_covariance     # row-major 2x2 covariance of (y, z): [yy, yz, zy, zz], m^2
float64 time_to_collision       # s from header.stamp to the collision (negative after it)
float64 time_to_collision_std   # standard deviation of time_to_collision, s
uint32 updates                  # predictions absorbed by this track since it started (0 when NO_BALL; 1 = a new track; counted in IN_HAND too)
uint32 windows_since_update     # windows since the last update (0 when TRACKING, >= 1 when COASTING, 0 when NO_BALL; either in IN_HAND)
