# The experiment family (docs/results.md): the tiny network on the synthetic `experiment` world, with the
# paper's temporal layout (7 frames 0.5 s apart, a 3 s span) and one small-scale recipe and budget shared by
# every method of every table (common.yaml). This file is the single-frame model (BEVFormer w/o TSA); the
# others add their temporal fusion and change nothing else.
_base_: [../tiny/bevformer_wotsa.yaml, common.yaml]
