# A cogtraj prediction set: each target's multimodal trajectory for the next 5 s.
# Arrays are flat, target-major (per target, then mode, then step).
uint32 stream_id  # perception stream of the answered frame
uint64 sequence  # sequence number of the answered frame
uint64 frame_timestamp_ns  # the frame's time, ns since the UNIX epoch
uint64 published_at_ns  # when the server published the set, ns since the UNIX epoch
string model  # the model and precision that answered
float32 step_s  # time between two predicted steps, s
uint32 steps  # predicted steps per mode
uint32 max_modes  # modes per target in the per-mode arrays
uint32[] agent_id  # per target: its agent id
uint8[] mode_count  # per target: modes filled (the rest are zero)
float32[] mode_probability  # per target and mode: probability
float32[] mu_s  # per target, mode and step: mean longitudinal position, m
float32[] mu_d  # per target, mode and step: mean lateral position, m
float32[] sigma_s  # per target, mode and step: longitudinal standard deviation, m
float32[] sigma_d  # per target, mode and step: lateral standard deviation, m
float32[] rho  # per target, mode and step: correlation of the two
float32[] inverse_ttc  # per target: largest inverse time to collision, 1/s
float32[] rti  # per target: risk tendency index
float32[] bmi  # per target: behaviour magnitude index
