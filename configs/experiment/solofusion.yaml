# Experiment-family SOLOFusion: the image-space cost volume (short-term stereo against t - 5, 0.5 s) and the
# long-term fusion of the BEVs at t - 5 ... t - 30 (the same 3 s span as CVT-Occ's 7 frames 0.5 s apart),
# trained by streaming under the recipe and budget of every experiment method (common.yaml); the network is
# tiny/solofusion.yaml's.
_base_: [../tiny/solofusion.yaml, common.yaml]
data:
  temporal:
    # Eight streams of scenes, each its own history, as the authors train (one stream per GPU, 8 GPUs), in the
    # form that keeps the grid's budget: one frame per step, the streams taken in turn (issue 35).
    streams: 8
