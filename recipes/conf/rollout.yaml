# Random-policy rollouts of the tasks: a GIF of the agent's top-camera view and a PNG of the scene per task.
tasks: [FetchMovingObstacle, FetchMovingCom, FetchDoubleObstacle, FetchSlideObstacle, FetchPush]
n_envs: 4
seed: 0
pixel_size: 64
gif_scale: 4          # nearest-neighbour upscaling of the 64 x 64 frames in the GIF
scene_size: 320       # the PNG: what a person sees from the top camera (arm, table, goal marker)
out_dir: runs/rollout
hydra:
  run:
    dir: ${out_dir}/.hydra/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
