# The whole DAG on a fresh clone with 2 CPU cores: few small houses, short trainings, few frames.
# Figures from it check that every stage runs and reads its predecessor; they are not benchmarks.
#   dvc exp run $(python -m flows.profile quick)
synth.scenes: 10
synth.max_rooms: 6
synth.difficulty.points_target: 300000
synth_extra.scenes: 4
segmenter.epochs: 2
segmenter.time_limit_s: 600.0
labeler.extra_rooms: 200
labeler.epochs: 3
labeler.furnished_test_rooms: 100
frames.width: 160
frames.height: 120
frames.frames_per_room: 6
