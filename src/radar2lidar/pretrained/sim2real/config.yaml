preset: sim2real
representation:
  rings: 40
  sectors: 120
  max_range: 80.0
  lidar_min_points: 3
  blank_rings: 0
  voxel_size: 0.5
  height_band:
  - -1.5
  - 3.0
  submap_max_distance: 80.0
  submap_max_yaw_deg: 90.0
  submap_min_motion: 0.2
  radar_normalise: minmax
simulation:
  world: town
  sessions: 2
  towns: 6
  seed: 200
  town_kind: mixed
  layout: mulran
  route_length: 1500.0
  speed: 10.0
  radar_rate_hz: 4.0
  lidar_rate_hz: 4.0
  lidar_model: hdl32
  lidar_columns: 720
  weather: clear
  weather_from_session: 1
  radar_sub_rays: 3
  radar_model: calibrated
  radar_randomise: true
  radar_echo_range: 100.0
  max_frames: null
  stride: 1
  map_height_median: 6.0
  map_height_sigma: 0.6
  map_vegetation_share: 0.3
model:
  base_channels: 16
  circular_padding: true
  variant: shared
  signature_size: 32
  signature_norm: unit
  transform_loss_weight: 0.2
  radar_input: as_prepared
training:
  method: joint
  mining: batch-hard
  radar_augment:
    enabled: true
    gain_sigma: 0.3
    streaks: 1.5
    spread: 0.5
    clutter: 0.02
    dropout: 0.3
    occlusion: 0.3
  precision: float32
  lr: 0.001
  lr_decay: 0.85
  batch_size: 16
  epochs: 10
  average_from_epoch: 0
  triplets_per_epoch: 3200
  margin: 0.02
  disco_margins:
  - 0.5
  - 0.2
  positive_radius: 1.5
  negative_radius: 5.0
  hard_negative_fraction: 0.25
  hard_negative_window: 50
  seed: 0
  num_threads: null
  bn_recalibration_batches: 16
  memory_frames: 0
  memory_start_epoch: 1
  memory_negative_radius: null
  map_render_share: 0.0
evaluation:
  distance_threshold: 3.0
  index: auto
  max_n: 25
  loop_exclusion_frames: 50
  sc_candidate_fraction: 0.01
  rerank_candidates: 100
  exhaustive_candidates: 50
  rerank_scan_context_weight: 0.25
  density_neighbours: 10
  density_exponent: 0.5
  density_pool: 1000
  recall_distances:
  - 1.0
  - 3.0
  - 5.0
  - 10.0
  tasks:
  - L2L
  - R2R
  - R2L
  - L2R
  backend: faiss
  index_probes: null
  ivf_nlist: null
  ivf_nprobe: 8
  hnsw_m: 32
  hnsw_ef_search: 64
  full_matrix_max_pairs: 25000000
  pr_top_k: 1000
  sweep_distances:
  - 1.0
  - 2.0
  - 3.0
  - 4.0
  - 5.0
  - 6.0
  - 7.0
  - 8.0
  - 9.0
  - 10.0
  sweep_margins:
  - 0.5
  - 1.0
  - 1.5
  - 2.0
