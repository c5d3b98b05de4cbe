action_space: ee_delta
chunk_horizon: '10'
control_hz: '20.0'
ee_link: tcp
gripper_index: '6'
instruction: pick the cyan cylinder and place it on the purple plate
position_scale_m: '0.05'
replan_steps: '5'
rotation_scale_rad: '0.5'
