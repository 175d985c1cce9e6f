# SPEC §3 task; epochs from SPEC §5 (paper Table II)
name: FetchMovingObstacle
epochs: 30
