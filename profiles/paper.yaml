# The paper's sizes (a GPU machine): the paper architectures, its labeler schedule, more houses.
#   dvc exp run $(python -m flows.profile paper)
synth.scenes: 400
synth_extra.scenes: 1600
segmenter.profile: paper
segmenter.epochs: 60
segmenter.batch_size: 8
segmenter.time_limit_s: null
labeler.profile: paper
