# paper Tables III-IV task (docs/design.md); epochs from paper Table II
name: FetchSlideObstacle
epochs: 30
