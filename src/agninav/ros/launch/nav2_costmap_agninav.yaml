# A nav2 costmap obstacle layer fed by the AgniNav scan (merge into your nav2 parameters; local_costmap shown).
# The scan follows REP-117: +inf = confirmed free (clears with inf_is_valid), NaN = unknown (ignored),
# finite = the nearest obstacle inside the robot's [0, H_max] band. Ranges end at the model's 5 m.
local_costmap:
  local_costmap:
    ros__parameters:
      plugins: ["agninav_layer", "inflation_layer"]
      agninav_layer:
        plugin: "nav2_costmap_2d::ObstacleLayer"
        enabled: true
        observation_sources: agninav_scan
        agninav_scan:
          topic: /scan
          data_type: "LaserScan"
          sensor_frame: base_link
          marking: true
          clearing: true
          inf_is_valid: true            # +inf clears: without it nav2 drops free space and never clears
          obstacle_max_range: 5.0       # the built-in model's range_max
          obstacle_min_range: 0.0
          raytrace_max_range: 5.0
          raytrace_min_range: 0.0
          min_obstacle_height: -0.1     # the scan is planar in base_link (z = 0): keep it inside the band
          max_obstacle_height: 2.0
          expected_update_rate: 0.5     # the node's watchdog_s: slower means the camera or the node stopped
