# docs/design.md task; epochs as paper Table II's — FetchPush: a sanity budget, not in the paper
name: FetchPush
epochs: 4
