# A run's checkpoint as a policy-only export (bbhgg.train.shipped; docs/agents.md):
# python recipes/export_policy.py run_dir=runs/FetchMovingObstacle/bbox_hgg/seed0 tag=best out=bbhgg/agents/FetchMovingObstacle
defaults:
  - _self_
  - override hydra/job_logging: stdout   # nothing of hydra's in the run folder or the export
run_dir: ???
tag: best            # best, latest, reached, or a checkpoint folder (best-000092)
actor: tested        # the actor the checkpoint tested (the average of the actor for best_average), or live | average
out: ???             # the export folder; the package's shipped agents live in bbhgg/agents/<Task>
overwrite: false     # replace an export already in out
hydra:
  run:
    dir: .
  output_subdir: null
