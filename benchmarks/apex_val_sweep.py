"""APEX inference settings (object filtering, thesis sec. 4.3.3) on the VALIDATION split.

    .venv/bin/python benchmarks/apex_val_sweep.py [--checkpoint models/apex_cpu/model.pt] [--data data/pushing]
        [--split val] [--settings all | NAME,...] [--out benchmarks/results/apex_val_sweep]
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session6 --checkpoints RUN_A/best.pt,RUN_B/best.pt \
        --out benchmarks/results/apex_val_select_session6
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session8 --out benchmarks/results/apex_val_readout_session8
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session9 --checkpoints RUN_A/best.pt,RUN_B/best.pt \
        --out benchmarks/results/apex_val_select_session9
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session10 --out benchmarks/results/apex_val_readout_session10
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session10b --out benchmarks/results/apex_val_readout_session10b
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session10c --checkpoints runs/apex_s10c/best.pt \
        --out benchmarks/results/apex_val_select_session10c
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session11 --out benchmarks/results/apex_val_slots_session11
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session11c --out benchmarks/results/apex_val_sigma_session11c
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session11e --checkpoints runs/apex_s11e/best.pt \
        --out benchmarks/results/apex_val_select_session11e
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session11f --checkpoints runs/apex_s11f/best.pt \
        --out benchmarks/results/apex_val_seed_session11f
    .venv/bin/python benchmarks/apex_val_sweep.py --rule device1 \
        --checkpoints runs/device/r64/model.pt,runs/device/r64g8/model.pt,runs/device/r128/model.pt \
        --out benchmarks/results/apex_val_select_device1
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session12 --checkpoints runs/apex_s12/best.pt \
        --out benchmarks/results/apex_val_select_session12
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session13 --checkpoints runs/apex_s13/best.pt \
        --out benchmarks/results/apex_val_select_session13
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session13b \
        --checkpoints $(ls runs/apex_s13b/val_0*.pt | awk -F'val_|[.]pt' '$2 >= 2500' | paste -sd,) \
        --out benchmarks/results/apex_val_select_session13b
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session15 \
        --checkpoints $(ls runs/apex_s15_128/val_0*.pt | paste -sd,) --out benchmarks/results/apex_val_select_session15
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session16 \
        --checkpoints $(ls runs/apex_s15_128/val_0*.pt | awk -F'val_|[.]pt' '$2 >= 800' | paste -sd,) \
        --out benchmarks/results/apex_val_select_session16
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session17 \
        --checkpoints $(ls runs/apex_s17_128/val_0*.pt | paste -sd,) --out benchmarks/results/apex_val_select_session17
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session18 --out benchmarks/results/apex_val_merge_session18
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session18b --out benchmarks/results/apex_val_merge_session18b
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session18c --out benchmarks/results/apex_val_merge_session18c
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session19 --checkpoints runs/apex_s19/best.pt \
        --out benchmarks/results/apex_val_select_session19
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session19b --checkpoints runs/apex_s19b/best.pt \
        --out benchmarks/results/apex_val_select_session19b
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session20 --out benchmarks/results/apex_val_merge_session20
    .venv/bin/python benchmarks/apex_val_sweep.py --rule session14 \
        --checkpoints $(ls runs/apex_s14*/val_0*.pt | awk -F'val_|[.]pt' '$2 % 1000 == 0' | paste -sd,) \
        --out benchmarks/results/apex_val_select_session14

Each setting overrides inference-time fields of the checkpoint's config (`pres_threshold`, the presence a
slot needs to be kept; `filter_min_mass`, the pixels it must own) and is scored with
`apex_tracker.evaluate.score_videos` (the figures of `python -m apex_tracker.evaluate`, ground truth at
its native resolution). The selection rule of session 5, fixed before the test split was run: the setting
with the fewest ID switches per video whose val arm rate stays >= 0.8 and whose ARI-FG, MSC-FG and ARI
each drop by at most 0.025 from the training setting (`train`). It never reads the test split unless told to.

Session 6 (`--rule session6`, fixed before any session-6 model was scored on test): the candidates are the
shipped model as it is (`shipped:as_is`) and each new checkpoint at the trained threshold (`train`) and at
0.7 (`pres0.7`). Among the rows with val arm rate >= 0.8 and at most 1 ID switch per video, the one with
the highest selection score (mean of ARI-FG, MSC-FG, ARI, the training's validation score) is chosen; a new
checkpoint replaces the shipped one only if chosen.

Session 8 (`--rule session8`, fixed before the 40 val videos were scored with it; 12 of them had been looked at
while trying it): the readout of the labels (`ApexConfig.readout`). The candidates are the shipped model as it
is (`as_is`: the argmax of the mixing weights m_k, threshold 0.7) and the same weights with the argmax of the
SGMM posterior responsibilities at the shipped threshold 0.7 (`posterior`) and at the trained 0.5
(`posterior_pres0.5`). The choice is the session-6 rule's: the highest score among the rows with arm rate
>= 0.8 and at most 1 ID switch per video. It chose `posterior`.
`--rule session8b` (fixed after that and before these rows were scored): `posterior` against `posterior_filter`
(the object filtering also counts pixels by the posterior) at 0.7 and 0.5, by the same rule; the test split is
run once, with the setting chosen here.

Session 9 (`--rule session9`, fixed before any session-9 checkpoint was trained or scored): new stage-2 fine-tunes
from the session-3 stage-1 weights with smaller boxes (`max_scale`) and more carried slots (`max_objects`) against
the shipped model as it is (`shipped:as_is`: posterior readout, threshold 0.7). Each new checkpoint is scored with
the posterior readout at 0.7 (`posterior_pres0.7`) and at 0.5 (`posterior_pres0.5`). The choice is the session-6
rule's: the highest score among the rows with arm rate >= 0.8 and at most 1 ID switch per video; a new checkpoint
replaces the shipped one only if chosen, and the test split is then run once with it.

Session 10 (`--rule session10`, fixed before the 40 val videos were scored with it; the first 20 of them had been
looked at while writing it): the resolution the labels are read at (`ApexConfig.readout_size`). The candidates are
the shipped model as it is (`as_is`: posterior readout at the model's 64x64, threshold 0.7) and the same weights
with the posterior read at 128x128, the pushing data's native size (`readout128`). `readout128` is chosen only
with a margin: a score at least 0.01 above `as_is`, MOTA at most 5 points below, arm rate >= 0.8 and at most 1 ID
switch per video; else `as_is` stays; and, when chosen, it must still meet the frame-rate bar (>= 20 fps,
`workcell bench apex`), measured after. The test split is run once, with the setting chosen here.
It chose `readout128` (shipped since then). `--rule session10b` (fixed before it was scored on any val video): the
128x128 read drew thin label lines along sharp background edges (the wall-table border), where the upsampled
background mean is blurred (docs/figures/apex_readout_resolution_val.png). `readout_local` lets the 128x128 read
choose at each pixel only among the labels the 64x64 read gives within one model pixel. Candidates: the shipped
model as it is (`as_is`) and `readout128_local`; since the change is for the published masks' sake, it is chosen
unless it is worse: score at least `as_is`'s - 0.005, MOTA at most 5 below, arm rate >= 0.8, at most 1 ID switch
per video. The test split is run once, with the setting chosen here.

Session 10c (`--rule session10c`, fixed before the run was trained): the thesis's inclusive KL(p || q) for z_what /
z_where (sec. 4.3.4; `inclusive_kl`, off since session 2 and never compared on the pushing data) in the shipped
stage 2 (from the session-3 stage-1 weights, residual propagation, presence by mask mass, `max_objects` 8,
`max_scale` 0.3, 3,871 iterations, one thread, seed 0). Candidates: the shipped model as it is (`shipped:as_is`) and
the new best.pt with the shipped inference options (`shipped_read`: threshold 0.7, posterior read at 128x128, local).
The new checkpoint replaces the shipped one only with a margin: score at least 0.01 higher, MOTA at most 5 lower,
arm rate >= 0.8 and at most 1 ID switch per video; the test split is then run once with it.

Session 11 (`--rule session11`, fixed before any val video was scored with it): the number of carried slots P
(`max_objects`, an inference option since session 11: it sizes only the recurrent state). The shipped model was
trained with P = 8 and keeps 6.8 of them present on average at the end of training (train_log.jsonl), most of them
on the arm; when all P are taken, the slots explaining the fewest pixels, the small objects, lose their place.
Candidates: the shipped model as it is (`as_is`, P = 8) and the same weights with P = 10 (`slots10`) and P = 12
(`slots12`). The highest-scoring of `slots10` / `slots12` replaces `as_is` only with a margin: score at least 0.01
above `as_is`, MOTA at most 5 below, arm rate >= 0.8 and at most 1 ID switch per video; the test split is then run
once, with the setting chosen here.
`--rule session11b` (fixed before the run was trained): the shipped stage 2 (session 10c's recipe from the
session-3 stage-1 weights: residual propagation, presence by mask mass, `max_scale` 0.3, inclusive KL, one thread,
seed 0) trained with P = 12 (`max_objects=12`; +4 components of 28, so fewer iterations fit the 2-hour budget: a
56-minute limit). Candidates: the shipped model as shipped after `--rule session11` (`shipped:as_is`) and the new
best.pt with the shipped inference options at its own P (`shipped_read`). It replaces the shipped one by the
session-10c rule: score at least 0.01 higher, MOTA at most 5 lower, arm rate >= 0.8 and at most 1 ID switch per
video; the test split is then run once with it.
`--rule session11c` (fixed after `--rule session11` was scored, where P = 10 / 12 changed the val score by -0.001,
and before these rows were scored): a temperature of the 128x128 posterior read (`readout_sigma_scale`, an inference
option since session 11: sigma_fg and sigma_bg multiplied by it in that read only). The second labels on objects lie
on the borders with the arm, where the upsampled mixing weights decide; a scale < 1 lets the frame's colours weigh
more. Candidates: the shipped model as it is (`as_is`, scale 1) and scales 0.5 (`sigma0.5`), 0.7 (`sigma0.7`) and 1.4
(`sigma1.4`). The highest-scoring of the three replaces `as_is` only with the session-11 margin (score at least 0.01
above, MOTA at most 5 below, arm rate >= 0.8, at most 1 ID switch per video); the test split is then run once, with
the setting chosen here.
`--rule session11d` (fixed before the run was trained; it replaces session11b, which was not run: P = 10 / 12 at
inference moved nothing, so the cap on carried slots is not what loses the small objects). In the val figures a
small object next to the gripper shares one component with it from the first frame on (one discovery cell of
32x32 pixels at 128 holds both), and once a propagated component explains it, the context term (eq. 4.18) keeps
discovery from taking it. The experiment: the shipped stage 2 (session 10c's recipe from the session-3 stage-1
weights, P = 8) with a finer discovery grid, G = 6 (`grid=6`: D = 36 cells of about 21x21 pixels at 128, the size of
the small objects; grid sizes no weight), in a 56-minute limit so that stage 1 + stage 2 stay within 2 hours.
Candidates and choice as `--rule session11b` (the session-10c rule: score at least 0.01 above `shipped:as_is`, MOTA
at most 5 lower, arm rate >= 0.8, at most 1 ID switch per video); the test split is then run once with it.
Not scored: the G = 6 run was stopped after 138 iterations (6 min): at 2.6 s per iteration alone (the shipped recipe:
0.85 s) the 56 minutes would hold about 1,300 iterations, and the shipped recipe's own 20-video val score at 1,500
iterations was 0.386 against 0.462 at its best (3,750; train_log.jsonl), so the run could not have told the grid
from the shorter training.
`--rule session11e` (fixed before the run was trained): the same first-frame merge, attacked at the same cost per
iteration. A discovered object's Bernoulli presence prior is 0.01 in the `cpu` preset (session 3, against too many
discoveries while training from scratch; the thesis-like default is 0.1), so a second discovery costs about
log(1/0.01) = 4.6 nats and one component covering the gripper and the small object next to it is cheap. The
experiment: the shipped stage 2 (session 10c's recipe from the session-3 stage-1 weights: P = 8, G = 4, `max_scale`
0.3, inclusive KL, one thread, seed 0, 3,871 iterations) with `pres_prior_disc=0.1`. Candidates and choice as
`--rule session11b` (the session-10c rule: score at least 0.01 above `shipped:as_is`, MOTA at most 5 lower, arm rate
>= 0.8, at most 1 ID switch per video); the test split is then run once with it.
Result: 0.603 against 0.626, MOTA -238 against -206 (benchmarks/results/apex_val_select_session11e.md); the shipped
model stays and the test split was not run. `--rule session11f` (fixed before the run was trained): how much of such
a difference one seed makes. The shipped stage 2 exactly (session 10c's recipe and command) with `--seed 1` instead
of 0, scored on val beside the shipped model with the shipped inference options; a measurement only, never shipped
(too little of session 11 is left to test and ship a new checkpoint), so the rule chooses nothing.

`--rule device1` (fixed in session 12, before any such model was trained: no accelerator was lent then): the
checkpoints `scripts/device_train_apex.sh` brings back from a lent accelerator (`runs/device/r64/model.pt`,
`r64g8`, `r128`: the shipped two-stage recipe with 4x the batch, with an 8x8 discovery grid, and at 128x128).
Candidates and scores as `--rule session10c` (each new checkpoint with the shipped inference options,
`shipped_read`); the highest-scoring new row that beats `shipped:as_is` by the margin (score at least 0.01 higher,
MOTA at most 5 lower, arm rate >= 0.8, at most 1 ID switch per video) is chosen, and then it must meet the frame-rate
bar on this machine (`workcell bench apex --checkpoint C --threads 1 --frames 600`, median of three runs >= 20 fps);
if it does not, the next such row is taken, and if none is left the shipped model stays. The test split is then
run once with the choice.

`--rule session12` (fixed in session 12 before the run was trained): longer training clips, toward the thesis's
full 20-frame sequences (our deviation: 5-frame clips). The shipped stage 2 (session 10c's recipe and command from
the session-3 stage-1 weights: P = 8, `max_scale` 0.3, inclusive KL, one thread, seed 0, `--stop-at 3871`) with
10-frame clips of batch 2 (`--set seq_len=10 --set batch_size=2`: the same frames per iteration, so about the
same time) instead of 5-frame clips of batch 4. Candidates and choice as `--rule session10c` (score at least 0.01
above `shipped:as_is`, MOTA at most 5 lower, arm rate >= 0.8, at most 1 ID switch per video); the test split is then
run once with it, and the frame-rate bar is unchanged (same architecture and inference options).

`--rule session13` (fixed in session 13 before the run was trained): more iterations in the same time. The shipped
stage 2 (session 10c's recipe from the session-3 stage-1 weights: P = 8, `max_scale` 0.3, inclusive KL, seed 0)
on both cores of the otherwise idle machine (`--threads 2`; a training step of it measured at 0.41 s against 0.58 s
on one thread, 10 steps each after 3 of warm-up) for the wall time the shipped stage 2 took, 55 min
(`--iterations 10000 --max-minutes 55`), so about 1.4x its 3,871 iterations; two threads do other arithmetic than
one, so this is also another draw of the run. Candidates and choice as `--rule session10c` (its best.pt with the
shipped inference options; score at least 0.01 above `shipped:as_is`, MOTA at most 5 lower, arm rate >= 0.8, at
most 1 ID switch per video); the test split is then run once with it, and the frame-rate bar is unchanged (same
architecture and inference options). Stage 1 (60 min) + this stage stays within the issue's 2 h.

`--rule session13b` (fixed in session 13 before the run was trained): which iteration of the shipped stage 2 to
ship. The training keeps the weights with the best score of its own validation (20 val videos, mask read at
presence 0.5), while the shipped model is read otherwise (presence 0.7, posterior at 128x128). So the shipped
stage 2 is run again exactly (session 10c's command, one thread, seed 0, `--stop-at 3871`; it gave the shipped
weights bit for bit before) with `--keep-val-checkpoints`, and each weight file kept from iteration 2,500 on
(after the presence temperature's anneal; 2,500, 2,750, ..., 3,750, 3,871; those the run has written by 23:15 UTC
if it is slower) is scored with the shipped inference options on the 40 val videos. The highest-scoring one
replaces the shipped model only by the margin of `--rule session10c` (score at least 0.01 above `shipped:as_is`,
MOTA at most 5 lower, arm rate >= 0.8, at most 1 ID switch per video); the test split is then run once with it.
The training and its time are the shipped ones; only the choice of the iteration differs.
Found 5 min into the run, before anything was scored: it does not repeat the shipped run. Its log differs from
the first logged line (iteration 50: loss -5.5247 against -5.5301), because the training data are session 11's
regenerated copy, which differs a little from the one the shipped model was trained on (docs/apex.md, Session 11).
Checked: session 10's code (commit cf393ba) on this data copy gives the same line to the last digit as today's
code, so the code repeats itself and the data changed. The candidates are another draw of the shipped recipe, as
session 11f's seed; the rule stays as written.

`--rule session14` (fixed in session 14 before the run was trained): a measurement, not a candidate. Does more
training of the shipped model raise its val score? The shipped weights are trained further (a third stage:
`--init models/apex_cpu/model.pt` with the shipped stage 2's `--set`s, the thesis's learning rate `--lr 1e-4`
instead of 4e-4, `--set tau_start=0.5` so the presence temperature stays at the shipped run's final 0.5, one
thread, seed 0, fp32 on this AMD EPYC, `--keep-val-checkpoints`, `--max-minutes 60`). The weight files of
iterations 1,000, 2,000, 3,000 (those written) are scored with the shipped inference options on the 40 val
videos. Stage 1 (60 min) + stage 2 (56 min) already use the issue's 2 h, so this run cannot be the `cpu` preset's
model whatever it scores: nothing is chosen and the test split is not run. A rise well above the seed spread
(0.009-0.035 below the shipped model in sessions 11-13) says the model is limited by training time.
Added before it was trained, 8 min after the first run started: a control on the other core, the same but at the
shipped stage 2's `--lr 4e-4` (`runs/apex_s14_lr4e-4`; its val_01000/02000/03000 scored alike), to tell a lower
learning rate from more iterations.

`--rule session15` (fixed in session 15 before the run was trained): a measurement, not a candidate. Does the
thesis's 128x128 resolution lift the val score above the 64x64 model's, which is at its resolution ceiling
(`benchmarks/results/apex_resolution_ceiling.md`: a perfect 64x64 segmentation scores ARI-FG 0.524 on val; the
shipped model 0.507)? The shipped weights are fine-tuned at 128x128 (`--init models/apex_cpu/model.pt --set
image_size=128 --set bg_mod_size=16`, the shipped stage 2's `--set`s, its lr 4e-4, `--set tau_start=0.5`, one
thread, seed 0, fp32 on this AMD EPYC, `--keep-val-checkpoints --set val_every=200`, `--max-minutes 60`; about 700
iterations at 5.1 s each, `benchmarks/results/apex_step_time_128.md`). Its weight files are scored with the shipped
inference options on the 40 val videos (read at 128, the model's own size). It cannot be the `cpu` preset's model:
the 64x64 stages already use the issue's 2 h, and at 128 the model alone takes 65 ms per frame on one thread (the
frame-rate bar is 50 ms). Nothing is chosen and the test split is not run. A score well above the shipped model's
after so few iterations says resolution, not training time, limits the 64x64 model.

`--rule session16` (fixed in session 16 before the run was resumed): a measurement, not a candidate. Session 15's
128x128 fine-tune climbed about 0.01 per 200 iterations and stopped 0.04 below the shipped model. Where does the
curve go? The same run is continued (`--resume`, the same preset and `--set`s, one thread, jemalloc,
`--max-minutes 110`, about 1,200 more iterations) and its weight files from iteration 800 on are scored with
the shipped inference options on the 40 val videos. Nothing is chosen and the test split is not run, for
session 15's reasons (beyond the 2 h; 65 ms per frame on one thread). If the last file scores above the shipped
model's 0.625, a 128x128 run is worth an accelerator's time (`scripts/device_train_apex.sh`'s r128); if it is
still below, the 64x64 model's shortfall is not the resolution alone.
Not run: session 16's machine was shut down before the resumed run ended, and `runs/apex_s15_128` went with it.

`--rule session17` (fixed in session 17 before its run): session 16's measurement redone from the start, since
session 15's run directory is gone. Session 15's command again (`--init models/apex_cpu/model.pt --set
image_size=128 --set bg_mod_size=16`, the shipped stage 2's `--set`s, `--set tau_start=0.5`, lr 4e-4, seed 0,
jemalloc, `--keep-val-checkpoints --set val_every=200 --set val_videos=10`) into `runs/apex_s17_128`, with
`--max-minutes` as long as the session leaves (about 80 min). All its weight files are scored with the shipped
inference options on the 40 val videos. Nothing is chosen and the test split is not run (session 15's reasons).
Two readings: files up to iteration 600 against session 15's (does the run repeat?), and files after 600 against
the shipped model's 0.625 (where does the curve go?), with session 16's conclusions.
(Found in session 18: session 17's machine had generated the val split with 200 videos, not the 40 of sessions
5-15, so its sweeps scored 200; the shipped model's 0.614 there is on 200 videos; on the first 40 it scores 0.625.)

`--rule session18` (fixed in session 18 before any val video was scored with it; the candidate colour distances
were read off 30 TRAIN videos, where 41 % of the touching pairs of segments of one object and 60 % of those of the
arm lie within 0.2, against 8 % of the pairs of different things): fragments merged in the published labels
(`ApexConfig.merge_colour`, an inference-only post-process, not the thesis's: two present foreground segments
touching along at least `merge_min_border` = 4 pixel edges at 128x128 whose mean frame colours differ by at most
`merge_colour` become one segment under the older track id). Why: on val, objects over 800 pixels are split into
3 labels on average (session 10's error count), and the arm into several components, each a false positive
against the objects-only tracking ground truth. Candidates: the shipped model as it is (`as_is`) and the same
weights with `merge_colour` 0.1 / 0.2 / 0.3 (`merge0.1`, `merge0.2`, `merge0.3`), scored on all 200 videos of this
machine's val split (`workcell dataset generate pushing --split val --scenes 200`; sessions 5-15 scored the first
40). The highest-scoring of the three replaces `as_is` only with the session-11 margin (score at least 0.01 above,
MOTA at most 5 below, arm rate >= 0.8, at most 1 ID switch per video); the frame-rate bar is then measured, and the
test split is run once with the setting chosen here.
It chose `merge0.2` (shipped since session 18).
`--rule session18b` (fixed after `--rule session18` was scored and its test run, before any val video was scored
with it; the candidates read off 40 TRAIN videos): the merge also joins touching segments whose z_what posterior
means point the same way (`ApexConfig.merge_what`: cosine distance 1 - cos at most that), the model's own appearance
code, whatever their mean colours. On the 40 train videos, of the touching pairs on one object 40 % merge by colour
(0.2) and 56 % by colour or z_what (0.1), while the pairs of an object and the arm go from 6 % to 9 % and of two
objects from 6 % to 9 % (colour alone at 0.25: 53 / 12 / 12 %). Candidates: the shipped model as it is (`as_is`,
`merge0.2`) and the same with `merge_what` 0.05 / 0.1 / 0.15 (`merge0.2_what0.05`, ...), on the 200 val videos. The
highest-scoring of the three replaces `as_is` only with the session-11 margin (score at least 0.01 above, MOTA at
most 5 below, arm rate >= 0.8, at most 1 ID switch per video); then the frame rate is measured and the test split
run once with the setting chosen here.
It chose `as_is` (0.653 at best against 0.647, under the margin).
`--rule session18c` (fixed after 18b was scored, before any val video was scored with it): a merged segment's id
kept from the previous frame (`ApexConfig.merge_keep_id`): the shipped merge relabels a group to its oldest member,
so the published id changes whenever an older track joins the group (test: 0.62 -> 0.89 ID switches per video with
the merge). Candidates: the shipped model as it is (`as_is`) and `merge0.2_keep_id`, on the 200 val videos. The
segmentation scores cannot change much (ids only), so the rule is not the margin's: `merge0.2_keep_id` replaces
`as_is` if it has fewer ID switches per video, a MOTA not lower, a score at most 0.005 below and arm rate >= 0.8;
then the test split is run once with the setting chosen here.
It chose `merge0.2_keep_id` (shipped since session 18).
`--rule session19` (fixed while the run trained, before any of its checkpoints was scored): session 10c's stage 2
trained again from the same stage-1 weights (models/apex_cpu/model.pt at commit fc3bb87) with the same settings,
for 56 min (the issue's 2 h with stage 1's 60), on the 2,000 training videos of the thesis's P2D size instead of
800, and in fp32 (session 18d: the earlier runs on AVX-512 CPUs without bf16 instructions trained in emulated bf16,
about 1.5x slower per iteration). Candidates: the shipped model as it is (`shipped:as_is`) and the run's best.pt
(the training's own choice on 20 val videos) read with the shipped options (`shipped_read_merge`), on the 200 val
videos. The new weights replace the shipped ones only with the session-10c margin (score at least 0.01 above, MOTA
at most 5 below, arm rate >= 0.8, at most 1 ID switch per video); then the frame rate is measured and the test
split run once.
It chose `shipped:as_is` (0.591 against 0.647).
`--rule session19b` (fixed after session19 was scored, before the run started): the same run on two torch threads
(`--threads 2`), which on this Xeon take 0.705 s per step against 1.016 on one
(benchmarks/results/apex_step_time_session19.md), so that the 56 min hold about as many iterations as session 10c's
3,871; candidates and margin as session19.
`--rule session20` (fixed before any val video was scored with it): a merged segment's id carried on after the track
that owned it left (`ApexConfig.merge_carry_id`). Session 18c found that most of the merge's extra ID switches come
from a group's oldest member leaving it: the group then publishes a remaining member's own id. With the option each
present track remembers the id it was published under and keeps publishing it while no present track owns that id.
Candidates: the shipped model as it is (`as_is`, `merge_keep_id` on) and `merge0.2_carry_id` (the same with
`merge_carry_id`), on the 200 val videos. Ids only, so session 18c's rule: `merge0.2_carry_id` replaces `as_is` if it
has fewer ID switches per video, a MOTA not lower, a score at most 0.005 below and arm rate >= 0.8; then the test
split is run once with the setting chosen here.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

REPO = Path(__file__).resolve().parents[1]
TRAIN = {"pres_threshold": 0.5, "filter_min_mass": 4.0}  # the setting the shipped model was trained with
SETTINGS: dict[str, dict[str, float | str]] = {
    "train": TRAIN,
    **{f"mass{m}": {**TRAIN, "filter_min_mass": float(m)} for m in (6, 8, 12, 16, 24)},
    **{f"pres{t}": {**TRAIN, "pres_threshold": t} for t in (0.3, 0.6, 0.7, 0.8, 0.9)},
    "pres0.7_mass24": {"pres_threshold": 0.7, "filter_min_mass": 24.0},
    "as_is": {},  # the checkpoint's own inference options
    "posterior": {"readout": "posterior"},  # labels from the SGMM posterior, the checkpoint's other options
    "posterior_pres0.5": {"readout": "posterior", "pres_threshold": 0.5},
    "posterior_pres0.7": {"readout": "posterior", "pres_threshold": 0.7},
    "posterior_filter": {"readout": "posterior_filter"},  # + the object filter counts pixels by the posterior
    "posterior_filter_pres0.5": {"readout": "posterior_filter", "pres_threshold": 0.5},
    "readout128": {"readout_size": 128},  # the posterior read at 128x128 (session 10), the checkpoint's other options
    "readout128_local": {"readout_size": 128, "readout_local": "true"},  # ... among the nearby 64x64 labels (10b)
    "shipped_read": {"pres_threshold": 0.7, "readout": "posterior", "readout_size": 128, "readout_local": "true"},  # 10c
    "slots10": {"max_objects": 10},  # carried slots P at inference (session 11), the checkpoint's other options
    "slots12": {"max_objects": 12},
    **{f"sigma{k}": {"readout_sigma_scale": k} for k in (0.5, 0.7, 1.4)},  # the 128x128 read's temperature (11c)
    **{f"merge{d}": {"merge_colour": d, "merge_min_border": 4} for d in (0.1, 0.2, 0.3)},  # fragments merged (18)
    **{f"merge0.2_what{w}": {"merge_colour": 0.2, "merge_min_border": 4, "merge_what": w} for w in (0.05, 0.1, 0.15)},
    "merge0.2_keep_id": {"merge_colour": 0.2, "merge_min_border": 4, "merge_keep_id": "true"},  # session 18c
    "merge0.2_carry_id": {"merge_colour": 0.2, "merge_min_border": 4, "merge_keep_id": "true",
                          "merge_carry_id": "true"},  # session 20
    "shipped_read_merge": {"pres_threshold": 0.7, "readout": "posterior", "readout_size": 128, "readout_local": "true",
                           "merge_colour": 0.2, "merge_min_border": 4, "merge_keep_id": "true"},  # 10c + 18 (session 19)
}
MARGIN, MOTA_DROP, WORSE = 0.01, 5.0, 0.005  # --rule session10 / session10b
COLS = [("ari_fg", "ARI-FG"), ("ari_fg_one_object", "ARI-FG 1 obj."), ("ari_fg_two_plus", "ARI-FG 2+ obj."), ("msc_fg", "MSC-FG"), ("ari", "ARI"), ("mot_mota", "MOTA"),
        ("mot_id_switches_per_video", "ID sw./video"), ("mot_matches", "Match %"), ("mot_misses", "Miss %"),
        ("mot_false_positives", "FP %"), ("robot_segmented_rate", "arm rate")]
DROP, ARM = 0.025, 0.8


def choose(rows: dict[str, dict]) -> str | None:
    """The session-5 rule (module docstring); None when no setting qualifies."""
    base = rows.get("train")
    if base is None:
        return None
    ok = [n for n, r in rows.items() if r["robot_segmented_rate"] >= ARM
          and all(base[k] - r[k] <= DROP for k in ("ari_fg", "msc_fg", "ari"))]
    return min(ok, key=lambda n: (rows[n]["mot_id_switches_per_video"], n != "train")) if ok else None


def score(r: dict) -> float:
    """The training's validation score: mean of ARI-FG, MSC-FG and ARI."""
    return (r["ari_fg"] + r["msc_fg"] + r["ari"]) / 3.0


def choose_session6(rows: dict[str, dict]) -> str | None:
    """The session-6 rule (module docstring); None when no row qualifies."""
    ok = [n for n, r in rows.items() if r["robot_segmented_rate"] >= ARM and r["mot_id_switches_per_video"] <= 1.0]
    return max(ok, key=lambda n: score(rows[n])) if ok else None


def choose_session10(rows: dict[str, dict]) -> str:
    """The session-10 rule (module docstring): ``readout128`` only with a margin over ``as_is``."""
    base, new = rows["as_is"], rows["readout128"]
    ok = (score(new) >= score(base) + MARGIN and new["mot_mota"] >= base["mot_mota"] - MOTA_DROP
          and new["robot_segmented_rate"] >= ARM and new["mot_id_switches_per_video"] <= 1.0)
    return "readout128" if ok else "as_is"


def choose_with_margin(rows: dict[str, dict], base_row: str = "shipped:as_is") -> str:
    """The session-10c rule (module docstring), also session 11's: the best other row only with a margin over
    ``base_row`` (score at least MARGIN higher, MOTA at most MOTA_DROP lower, arm rate, ID switches); else ``base_row``."""
    base = rows[base_row]
    ok = [n for n, r in rows.items() if n != base_row and score(r) >= score(base) + MARGIN
          and r["mot_mota"] >= base["mot_mota"] - MOTA_DROP and r["robot_segmented_rate"] >= ARM
          and r["mot_id_switches_per_video"] <= 1.0]
    return max(ok, key=lambda n: score(rows[n])) if ok else base_row


def choose_session10b(rows: dict[str, dict]) -> str:
    """The session-10b rule (module docstring): ``readout128_local`` unless it is worse than ``as_is``."""
    base, new = rows["as_is"], rows["readout128_local"]
    ok = (score(new) >= score(base) - WORSE and new["mot_mota"] >= base["mot_mota"] - MOTA_DROP
          and new["robot_segmented_rate"] >= ARM and new["mot_id_switches_per_video"] <= 1.0)
    return "readout128_local" if ok else "as_is"


def choose_session18c(rows: dict[str, dict]) -> str:
    """The session-18c rule (module docstring): ``merge0.2_keep_id`` if it switches ids less and loses nothing else."""
    base, new = rows["as_is"], rows["merge0.2_keep_id"]
    ok = (new["mot_id_switches_per_video"] < base["mot_id_switches_per_video"] and new["mot_mota"] >= base["mot_mota"]
          and score(new) >= score(base) - WORSE and new["robot_segmented_rate"] >= ARM)
    return "merge0.2_keep_id" if ok else "as_is"


def choose_session20(rows: dict[str, dict]) -> str:
    """The session-20 rule (module docstring): ``merge0.2_carry_id`` if it switches ids less and loses nothing else."""
    base, new = rows["as_is"], rows["merge0.2_carry_id"]
    ok = (new["mot_id_switches_per_video"] < base["mot_id_switches_per_video"] and new["mot_mota"] >= base["mot_mota"]
          and score(new) >= score(base) - WORSE and new["robot_segmented_rate"] >= ARM)
    return "merge0.2_carry_id" if ok else "as_is"


def _margin_over_as_is(rows: dict[str, dict]) -> str:
    """Session 11's rules: another setting of the one checkpoint only with the margin over its ``as_is``."""
    return choose_with_margin(rows, "as_is")


def _margin_text(rule: str, chosen: str | None) -> str:
    return (f"Rule ({rule}): a new checkpoint only if its score is at least {MARGIN} above `shipped:as_is`'s, its "
            f"MOTA at most {MOTA_DROP:g} below, arm rate >= {ARM} and at most 1 ID switch per video -> **{chosen}**.")


def _best_of_text(rule: str, chosen: str | None) -> str:
    others = ", ".join(f"`{n}`" for n in RULES[rule].settings[1:])
    return (f"Rule ({rule}): the highest-scoring of {others} only if its score is at least {MARGIN} above "
            f"`as_is`'s, its MOTA at most {MOTA_DROP:g} below, arm rate >= {ARM} and at most 1 ID switch per video, "
            f"else `as_is` -> **{chosen}**.")


def _highest_text(rule: str, chosen: str | None) -> str:
    return (f"Rule ({rule}): the highest score (mean of ARI-FG, MSC-FG, ARI) among the rows with arm rate >= {ARM} "
            f"and at most 1 ID switch per video -> **{chosen}**.")


class Rule(NamedTuple):
    """One selection rule (module docstring): which rows it scores and how it chooses among them.

    ``kind``: "checkpoints" scores ``shipped:as_is`` and every ``--checkpoints`` entry read with each of ``settings``;
    "settings" scores ``settings`` of the one ``--checkpoint``; "sweep" (session 5) the ``--settings`` asked for,
    ``settings`` with ``--settings all``."""

    kind: str
    settings: tuple[str, ...]
    choose: Callable[[dict[str, dict]], str | None]
    text: Callable[[str, str | None], str]


SESSION5 = tuple(n for n in SETTINGS if n == "train" or n.startswith(("mass", "pres")))  # --settings all (session 5)
SHIPPED_READ = ("shipped_read",)  # each new checkpoint read with the shipped inference options (session 10c on)


def _measurement(name: str, what: str) -> Rule:
    """A rule that scores new checkpoints with the shipped read and chooses nothing (the shipped model stays)."""
    return Rule("checkpoints", SHIPPED_READ, lambda rows: "shipped:as_is", lambda r, c: (
        f"Rule ({name}): {what}; nothing is chosen, the shipped model stays."))


# session11b and session11d were declared but never scored (module docstring), so they have no entry
RULES: dict[str, Rule] = {
    "session5": Rule("sweep", SESSION5, choose, lambda r, c: f"Rule: fewest ID switches per video with arm rate >= {ARM} and "
                     f"ARI-FG, MSC-FG, ARI each at most {DROP} below `train` -> **{c}**."),
    "session6": Rule("checkpoints", ("train", "pres0.7"), choose_session6, _highest_text),
    "session8": Rule("settings", ("as_is", "posterior", "posterior_pres0.5"), choose_session6, _highest_text),
    "session8b": Rule("settings", ("posterior", "posterior_filter", "posterior_filter_pres0.5"), choose_session6, _highest_text),
    "session9": Rule("checkpoints", ("posterior_pres0.7", "posterior_pres0.5"), choose_session6, _highest_text),
    "session10": Rule("settings", ("as_is", "readout128"), choose_session10, lambda r, c: (
        f"Rule (session10): `readout128` if its score is at least {MARGIN} above `as_is`'s, its MOTA at most "
        f"{MOTA_DROP:g} below, arm rate >= {ARM} and at most 1 ID switch per video, else `as_is` -> **{c}**.")),
    "session10b": Rule("settings", ("as_is", "readout128_local"), choose_session10b, lambda r, c: (
        f"Rule (session10b): `readout128_local` unless its score is more than {WORSE} below `as_is`'s, its MOTA "
        f"more than {MOTA_DROP:g} below, arm rate < {ARM} or more than 1 ID switch per video -> **{c}**.")),
    "session10c": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session11": Rule("settings", ("as_is", "slots10", "slots12"), _margin_over_as_is, _best_of_text),
    "session11c": Rule("settings", ("as_is", "sigma0.5", "sigma0.7", "sigma1.4"), _margin_over_as_is,
                       _best_of_text),
    "session11e": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session11f": _measurement("session11f", "a measurement of the spread between seeds"),
    "device1": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session12": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session13": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session13b": Rule("checkpoints", SHIPPED_READ, choose_with_margin, _margin_text),
    "session14": _measurement("session14", "a measurement of more training (beyond the issue's 2 h)"),
    "session15": _measurement("session15", "a measurement of a 128x128 fine-tune (beyond the issue's 2 h and too "
                              "slow for the frame-rate bar on one thread)"),
    "session16": _measurement("session16", "a measurement, session 15's 128x128 fine-tune continued"),
    "session17": _measurement("session17", "a measurement, session 15's 128x128 fine-tune run again for longer"),
    "session18": Rule("settings", ("as_is", "merge0.1", "merge0.2", "merge0.3"), _margin_over_as_is, _best_of_text),
    "session18b": Rule("settings", ("as_is", "merge0.2_what0.05", "merge0.2_what0.1", "merge0.2_what0.15"),
                       _margin_over_as_is, _best_of_text),
    "session18c": Rule("settings", ("as_is", "merge0.2_keep_id"), choose_session18c, lambda r, c: (
        f"Rule (session18c): `merge0.2_keep_id` if it has fewer ID switches per video than `as_is`, a MOTA not lower, "
        f"a score at most {WORSE} below and arm rate >= {ARM}, else `as_is` -> **{c}**.")),
    "session19": Rule("checkpoints", ("shipped_read_merge",), choose_with_margin, _margin_text),
    "session19b": Rule("checkpoints", ("shipped_read_merge",), choose_with_margin, _margin_text),
    "session20": Rule("settings", ("as_is", "merge0.2_carry_id"), choose_session20, lambda r, c: (
        f"Rule (session20): `merge0.2_carry_id` if it has fewer ID switches per video than `as_is`, a MOTA not lower, "
        f"a score at most {WORSE} below and arm rate >= {ARM}, else `as_is` -> **{c}**.")),
}


def _label(ck: str, cks: list[str]) -> str:
    """A row's name: the run directory, or run/file where several checkpoints come from one run."""
    run = Path(ck).parent.name
    return run if [Path(c).parent.name for c in cks].count(run) == 1 else f"{run}/{Path(ck).stem}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(REPO / "models" / "apex_cpu" / "model.pt"))
    p.add_argument("--data", default=str(REPO / "data" / "pushing"))
    p.add_argument("--split", default="val", help="val (default); choosing settings on test is not clean practice")
    p.add_argument("--settings", default="all", help=f"comma-separated names, or 'all': {', '.join(SETTINGS)}")
    p.add_argument("--limit", type=int, default=None, help="first N videos only")
    p.add_argument("--rule", choices=tuple(RULES), default="session5",
                   help="session5: settings of one --checkpoint; session8 / 8b / 10 / 10b / 11 / 11c: fixed settings of it; "
                        "the others: --checkpoints against the shipped model (module docstring)")
    p.add_argument("--checkpoints", default="", help="rules that score new checkpoints: comma-separated paths (run dir names label them)")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "apex_val_sweep"))
    args = p.parse_args(argv)
    import torch
    from tqdm import tqdm

    from apex_tracker.checkpoint import INFERENCE_FIELDS, load_model, set_inference_options
    from apex_tracker.data import VideoFolder
    from apex_tracker.evaluate import _native_gt, score_videos
    from workcell.paths import repo_relative as shown

    torch.set_num_threads(1)
    rule = RULES[args.rule]
    if rule.kind == "checkpoints":
        cks = [c.strip() for c in args.checkpoints.split(",") if c.strip()]
        if not cks:
            print(f"error: --rule {args.rule} needs --checkpoints", file=sys.stderr)
            return 2
        jobs = [("shipped:as_is", args.checkpoint, "as_is")]
        jobs += [(f"{_label(c, cks)}:{n}", c, n) for c in cks for n in rule.settings]
    elif rule.kind == "settings":
        jobs = [(n, args.checkpoint, n) for n in rule.settings]
    else:
        names = list(rule.settings) if args.settings == "all" else [n.strip() for n in args.settings.split(",") if n.strip()]
        unknown = [n for n in names if n not in SETTINGS]
        if unknown:
            print(f"error: unknown settings {unknown}; known: {', '.join(SETTINGS)}", file=sys.stderr)
            return 2
        jobs = [(n, args.checkpoint, n) for n in names]
    rows = {}
    for row, ck, n in tqdm(jobs, desc="settings", unit="setting"):
        model = load_model(ck)
        set_inference_options(model, [f"{k}={v}" for k, v in SETTINGS[n].items()])
        folder = VideoFolder(Path(args.data) / args.split, model.cfg.image_size, limit=args.limit)
        vids = [v.name for v in folder.videos]
        opts = {"checkpoint": shown(ck), **{k: getattr(model.cfg, k) for k in INFERENCE_FIELDS}}
        rows[row] = {"options": opts if args.rule != "session5" else SETTINGS[n],
                     **score_videos(model, folder.videos, _native_gt(folder.dir, vids))}
        rows[row]["score"] = score(rows[row])
    chosen = rule.choose(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = "python benchmarks/apex_val_sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
    out.with_suffix(".json").write_text(json.dumps({"command": cmd, "split": args.split, "chosen": chosen, "rows": rows}, indent=1))
    counts = ", ".join(sorted({f"{int(r['videos'])} videos ({int(r['frames'])} frames)" for r in rows.values()}))
    lines = [f"# APEX inference settings on the {args.split} split", "", f"Command: `{cmd.strip()}`; checkpoint `{shown(args.checkpoint)}`; "
             f"scored on {counts} of {shown(Path(args.data) / args.split)}", "",
             "| setting | options | score | " + " | ".join(c for _, c in COLS) + " |", "|---|---|---|" + "---|" * len(COLS)]
    for n, r in rows.items():
        lines.append(f"| {n}{' (chosen)' if n == chosen else ''} | `{json.dumps(r['options'])}` | {r['score']:.3f} | "
                     + " | ".join(f"{r[k]:.3f}" for k, _ in COLS) + " |")
    lines += ["", rule.text(args.rule, chosen)]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
