# The experiment family's recipe and budget, shared by every method of every table (docs/results.md): each
# network's experiment config takes its tiny config and then this file.
eval:
  speed_split: median   # fast / slow at the median scene speed of the val split: two equal halves (the paper)
# The budget of every experiment run: 3 epochs of 170 steps, each epoch the first 170 frames of a fresh shuffle
# of the 1,920 training frames (510 steps; the cosine spans them all). With 3 seeds, the 13 cells of
# experiments/paper.yaml cost about 10 hours on the 2-core VM (docs/results.md).
train:
  epochs: 3
  epoch_length: 170
