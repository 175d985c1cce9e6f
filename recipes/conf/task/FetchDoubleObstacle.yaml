# paper Tables III-IV task (docs/design.md); epochs from paper Table II
name: FetchDoubleObstacle
epochs: 30
