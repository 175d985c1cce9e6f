# HER: the env's own goals, plain -1/0 reward (docs/design.md, "Methods"); the MethodConfig defaults
name: her
