# SPEC §3 task; epochs from SPEC §5 (paper Table II) — FetchPush: a sanity budget, not in the paper
name: FetchPush
epochs: 4
