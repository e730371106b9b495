#pragma once
// The observation half of the fast likelihood (paper §5.1, §5.3): the frame's coloured voxels,
// the observed mixture G fitted to them by blob EM from pose hypotheses, the failure test, and
// the appearance model learned from fits at known poses. The tracker drives it with its own
// hypotheses; `pirouette blobs` drives it with given poses (the ground truth or a track).
//
// Which hypothesis' fit becomes G: the paper keeps the maximum-likelihood one. Measured here,
// EM moves blobs onto the voxels from almost any start, so the likelihoods of right and wrong
// starts differ by less than their noise (frame 0 of the choreography's test phrase: the start
// turned by 315° fits better than the true heading), while D_KL(F_h‖G_h) — how far EM had to
// pull the start's blobs — is 0.8 at the true heading against ≥ 1.8 at every other, in all of
// four frames tried. So G is, among the fits within 0.25 nats/voxel of the best likelihood
// (a start whose blobs found no voxels never moves, and must not win), the one that kept
// closest to its hypothesis.
//
// Failure test: L/N − L₁/N, the log-likelihood per voxel of the chosen mixture minus that of
// one Gaussian (space × colour) fitted to all voxels. Both move alike when the subject or the
// voxel size scales, so one threshold serves: a mixture that explains the hull no better than
// a single blob has lost the body. A hull too small or too big to be a person is no body either.
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "core/colour_blob.h"
#include "pipelines/blob_em/blob_em.h"
#include "tracking/voxel_summary.h"
#include "tracking/voxels.h"
#include "vision/appearance.h"

namespace pirouette::tracking {

struct ObserverOptions {
  int em_iterations = 5;
  // Blob EM iterations per frame when learning the appearance. At a known pose (the ground
  // truth) one E-step from where the pose puts the blobs and one M-step measure what lies there;
  // more let blobs slide onto their neighbours' voxels of another colour (an upper arm's blob
  // onto the chest's blue, keeping only the sleeve's edge), and the colour change along the bone
  // that the split looks for is gone: on the studio's test phrase at the true poses, the upper
  // arms' squared colour–position correlation is 0.61–0.63 after one iteration, 0.09–0.26
  // after five. At an estimated pose EM must be free to move the blobs onto the body.
  int learn_iterations = 1;
  // A frame's fit runs every start for this many EM iterations, then only the best (by
  // BlobObserver::fit's choice, then by likelihood) for the rest; 0: every start runs every
  // iteration. (A search does the same with search_prune_after and keeps the best search_keep;
  // search_keep 0: a search fits every start to the end.) Measured with 1
  // (VLMM, 150 frames): in a frame's fit the start chosen after one iteration was the one chosen
  // after five on all 968 frames of seed 1 on the studio's test phrase and CMU 60_12, 94_13,
  // 135_04 (always the last estimate).
  // A search keeps the best 96 of its 360 starts after two iterations: the search's blob EM
  // 845–950 → ~510 ms on CMU 135_04. Since the measured layout and the 24 refined starts the
  // best 24 are re-ranked by articulated EM, and the choice hardly changes (VLMM, 150 frames,
  // every start fitted → 96 after 2): the test phrase, seeds 1–6, 83.5, 82.5, 79.3, 84.6, 79.1,
  // 84.2 → 83.1, 82.5, 79.3, 84.6, 79.1, 84.2 mm (seeds 2–6 identical) at 23.9–33.1 → 26.7–34.6
  // fps; CMU seeds 1–3, 60_12 identical (195, 141, 200 mm; 28.8–29.3 → 30.5–31.0 fps), 94_13
  // 261, 290, 261 → 271, 289, 266 (18.8–22.3 → 18.2–24.2 fps), 135_04 seeds 1–6 428, 455, 337,
  // 403, 440, 458 → 426, 455, 428, 429, 285, 441 (20.6 → 22.0 fps on average). The best 64
  // after one iteration was faster (~340 ms) but not level: test phrase 80.7, 81.3, 125.7, 97.3,
  // 78.6, 80.9. (With the hand-set layout and 8 refined starts, keeping 64 after one iteration
  // gave 135_04 280, 399, 387 mm, seeds 1–3, against 165, 244, 203 with none dropped.)
  // search_keep 0: a search fits every start to the end.
  int prune_after = 1;
  int search_keep = 96;
  int search_prune_after = 2;  // a search's fits: every start this many iterations, then search_keep
  // A search's fits (Detail::kSearch) run on every k-th voxel, each standing for k (weight k);
  // its best start is then fitted again on every voxel. 1: every voxel. 2 since the measured
  // layout (assets/body/default.body), with 24 refined starts (TrackerOptions::refine_starts),
  // VLMM, 150 frames, every start then fitted all five iterations (search_keep 0): the test phrase 83.5, 82.5, 79.3, 84.6, 79.1, 84.2 mm (seeds 1–6) at
  // 30.8–32.1 fps (23.2 for seed 1, which lost two frames) against 81.6, 79.1, 98.0, 79.9, 81.8,
  // 82.3 at 28.4–29.2 with stride 1 and 16 starts; CMU (seeds 1–3) 60_12 195, 141, 200 against
  // 149, 141, 216, 94_13 261, 290, 261 against 293, 267, 260, 135_04 428, 455, 337 against 428,
  // 433, 427, at 27–30 / 19–23 / 17–24 fps against 14–26 / 6–15 / 9–15. (With the hand-set
  // layout and 8 starts, 2 was worse on CMU: 142, 672 and 496 mm on average against 137, 554
  // and 466.)
  int search_stride = 2;
  // A recovery's (Detail::kRecovery) first search_prune_after iterations, which only rank its
  // starts for pruning, run on every search_starts_stride-th of its voxels (each standing for
  // that many); 1: on its voxels. Not the first frame's search: the appearance is learned at
  // the poses it leads to. There, ranking on every 4th (every 8th voxel) led CMU 60_12's frame 0
  // with a pose 174 mm off (max joint) instead of 73, and every 2nd with one 175 mm off; 60_12
  // then averaged 192.3 mm over 150 frames (seeds 1–6) against 166.9. A search's blob EM over
  // its 360 starts took 545–626 ms ranked on the search's voxels, 232 ranked on every 4th (CMU
  // 135_04, seed 1); a recovery's refinements take another ~190–250.
  int search_starts_stride = 4;
  double outlier_weight = 0.05;  // the visual hull's ghost volume, for blob EM
  double lost_gain = 0.25;       // nats per voxel over one Gaussian; below: lost
  // D_KL(F_h‖G_h) of the chosen start above which every start was wrong: EM had to pull the
  // blobs too far. Measured on the studio's test phrase: 0.47–0.78 from the previous frame's true
  // pose, 3.8–5.1 from that pose turned around in place (a wrong start the gain cannot see).
  // 2.5: each flag is a ~0.7 s search, and with refinements on the skeletal appearance
  // (tracker.h, refine_layout_geometry) the test phrase's first 150 frames flagged 1–3 frames
  // a run at 2 (seeds 1–6: 69.4 mm average max-joint at 23.8–34 fps), none but one at 2.5
  // (69.5 mm at 32.8–39.7 fps); the whole phrase (671 frames) gave 82.2 mm on average at 2 and
  // 82.8 at 2.5 but 89.5 at 3 (88.1, 81.7, 98.5, 82.4, 89.7, 96.7: some searches there catch
  // real failures); CMU 135_04 186.5 at 2, 174.2 at 2.5, 140.1 at 3 (60_12 and 94_13 flagged
  // nothing). (With the learned appearance in the refinements, an older tracker: 2 was kept,
  // as 2.5 and 3 raised the whole phrase's error at some seeds by up to 30 and 100 mm.)
  // 3 since the layout follows the subject's proportions (body/body_model.h): at 2.5, CMU
  // 135_04's kick flagged frame 97 (D_KL 2.53–2.65) at three seeds of six, and each search
  // recovered with the legs swapped, ~1 m off for 40 frames (310–316 mm average max-joint
  // against 86–92 at the other seeds); at 3 frame 97 is not flagged (frame 138 is, D_KL 3.13–3.30,
  // at four seeds, and its search recovers) and all six give 86–91 mm.
  // The test phrase's first 150 frames are the same at both (seeds 1–3, none flagged); the whole
  // phrase (seeds 1–3) 64.9, 66.3, 64.1 mm at 3, 64.0 on average at 2.5. With the hull's ghosts in the
  // refinement (pose_refiner.h) the threshold hardly matters: 2.5 / 3 / 3.5 gave 135_04 76.3 /
  // 76.4 / 75.4 mm (seeds 1–3), 60_12, 94_13 and the test phrase the same at all three.
  double max_divergence = 3;
  int min_voxels = 100;          // fewer: nothing to track (lost)
  // More hull than this is no body (a person is ~0.07 m³, ~0.15 with the ghosts of 4 cameras):
  // the lights went out or the background changed, and the frame is lost.
  double max_hull_volume = 0.6;  // m³
  double voxel = 0.02;           // m, the hull's voxel size
  // Every frame's blob EM runs on blocks of fit_block³ voxels merged into one weighted voxel
  // (tracking/voxel_summary.h); 1: on the voxels themselves. Appearance learning and the search's
  // lead always fit every voxel (the search's starts every search_stride-th). 1 by default: 2
  // makes the tracker ~1.4× faster, but on the studio's test phrase and CMU 60_12 its error grew
  // (see Detail).
  int fit_block = 1;
  // A frame's fit (Detail::kFrame) runs its starts' prune_after iterations on every
  // starts_stride-th of its voxels, the chosen start's iterations before coarse_iterations (never
  // the last) on every coarse_stride-th, and the rest on every voxel; each voxel of a stride k
  // stands for itself and the k − 1 after it (the weights sum to the voxels'), and a blob needs k
  // times blob EM's min_count behind it to move. EM's early iterations only have to bring the
  // blobs near and tell the starts apart; the last one sees every voxel. Stride 1: every voxel.
  // Measured (VLMM, 150 frames, against every iteration on every voxel, the same binary):
  // bench blobs' tracker schedule (12 000 voxels, 4 × 24 blobs, 5 iterations) 11.2 → 4.6–4.8 ms;
  // blob EM in the tracker 9.5–10.8 → 4.2–4.7 ms a frame; the test phrase, seeds 1–6, 84.3,
  // 80.8, 80.5, 79.0, 84.0, 82.9 → 85.6, 81.8, 80.7, 80.1, 82.3, 82.5 mm at 27–34 → 33–46 fps;
  // CMU seeds 1–3 60_12 141, 145, 143 → 195, 161, 193, 94_13 264, 291, 294 → 289, 265, 263,
  // 135_04 435, 454, 358 → 360, 163, 283 at 16–33 → 25–42 fps. Fitted at the true poses (`blobs`,
  // one start, CMU 60_12): blob means 3.98 / 3.99 cm from the model's, 37 % within 3 cm either
  // way, with every 4th voxel for four iterations; with every 8th, 4.07 cm and 35 %. On a
  // synthetic frame the schedule leaves the means ~0.3 cm further from the truth
  // (BlobObserver.AFrameFitOnCoarseVoxelsFirst… in tests/tracking/blob_observer_test.cc). Without
  // the min_count rule a blob behind one coarse voxel collapsed onto it (σ 6 mm, D_KL(F‖G) 0.6 →
  // 3.5 on CMU 60_12 frame 126). Searches keep search_stride: their 360 starts on every 8th or 4th
  // voxel lost CMU 94_13 (585–650 mm, seeds 1–3).
  int starts_stride = 8;
  int coarse_stride = 4;
  int coarse_iterations = 4;
};

// The voxels of a frame's fit by iteration (ObserverOptions::starts_stride, coarse_stride,
// coarse_iterations): iterations before `end` (from the previous level's end) on every
// `stride`-th voxel, the last level on every voxel (stride 1). `pruned`: the starts are pruned
// after prune_after iterations (more starts than are kept), which then form the first level.
struct StrideLevel {
  std::uint32_t end;
  std::uint32_t stride;
  bool starts;  // the starts' level (every starts_stride-th voxel), else coarse_stride's or every voxel
};
std::vector<StrideLevel> frameFitLevels(const ObserverOptions& options, std::uint32_t iterations, bool pruned);

// Which voxels a fit runs on. kFrame, the summary of fit_block³ blocks, for the fits of every
// frame; kFull, every voxel, for what has to be right once: appearance learning and a search's
// lead (kSearch below: its many starts).
// Measured with fit_block = 2 on lavapipe (bench track, studio's test phrase, 1000 particles,
// frames 0:40 with frame 0's search, before prune_after): blob EM per frame 31 → 7 ms, the
// tracker 11 → 16 fps.
// The cost: at the true poses of CMU 60_12 frames 0–59 the share of observed blobs within 3 cm
// of the model's fell from 0.56 to 0.41 and D_KL(F‖G) rose from ~0.5 to ~0.8 (the studio's
// phrase: 0.558 → 0.546), so the failure test flags more frames. After the
// jump cut of tests/cli/track_test.cc a search on the summary stayed lost at 890 mm; on every
// voxel it recovers (136 mm). Tracking 150 frames, average max-joint mm, every voxel / summary
// with searches on every voxel: studio phrase 137, 143 / 177, 257 (seeds 1, 2); CMU 60_12
// 195 / 221, 94_13 462 / 452, 135_04 238 / 228 (seed 1). Single runs of the VLMM tracker swing
// by 100 mm and more with any change, but the studio's phrase got worse at both seeds.
// kSearch, every search_stride-th voxel (every other voxel by default), for the many starts of a search;
// kRecovery, the same for a search on a frame lost while tracking, whose starts are ranked for
// pruning on fewer voxels (ObserverOptions::search_starts_stride).
enum class Detail { kFrame, kFull, kSearch, kRecovery };

// Whether a frame's hull can hold a body at all.
enum class Presence { kBody, kTooFewVoxels, kTooMuchHull, kCameraDark };
std::string toString(Presence presence);

struct BlobFit {
  std::vector<ColourBlob> blobs;  // G, in model-blob order
  double log_likelihood = 0;      // per voxel
  double gain = 0;                // the failure test's statistic, nats per voxel
  double divergence = 0;          // D_KL(F_h‖G_h) of the chosen start h: how far EM pulled it
  int hypothesis = 0;             // the start it came from
};

class BlobObserver {
 public:
  // `fitter` is the blob EM pass of one backend.
  BlobObserver(const body::BodyModel& subject, vision::AppearanceModel appearance, blob_em::BlobFitter& fitter,
               ObserverOptions options);

  // Takes a frame's voxels (their summary) for the fits that follow.
  Presence load(const Voxels& voxels);
  // Blob EM from the given poses, the fit chosen as above; `scores` gets every hypothesis'
  // −D_KL(F_h‖G_h), −∞ for those that explain the voxels too poorly or were left after
  // prune_after iterations (ObserverOptions).
  BlobFit fit(const std::vector<Eigen::VectorXd>& poses, std::vector<double>* scores = nullptr, Detail detail = Detail::kFrame);
  // The failure test: the mixture explains the hull no better than one blob, or every start
  // was wrong.
  bool lost(const BlobFit& fit) const { return !lostReason(fit).empty(); }
  // Why the failure test flags the fit, for the log and blobs.jsonl; empty when it does not.
  std::string lostReason(const BlobFit& fit) const;

  // Learns the appearance from frames whose poses are known, in rounds of fit → learn until the
  // split/merge settles (one round when nothing splits: with split_merge.split false, the
  // layout's blobs measured). Returns the number of blobs split or merged in all.
  // From the same fits it learns the skeletal appearance (below).
  int learnAppearance(const std::vector<Voxels>& frames, const std::vector<Eigen::VectorXd>& poses,
                      const vision::SplitMergeOptions& split_merge = {});

  // The blobs G is fitted from and compared with (particle_kl): what blob EM finds on the
  // voxels, geometry included.
  const vision::AppearanceModel& appearance() const { return appearance_; }
  // The same blobs with the layout's geometry: learned colours (and splits) on the offsets,
  // sizes and weights the body file measured at true poses (SplitMergeOptions::
  // keep_layout_geometry). The learning poses are the tracker's, a few degrees off, and a
  // learned geometry keeps their error; the layout's was measured at true poses, if on other
  // takes (tracker.h, refine_layout_geometry, has what each costs). Until learning, and for a
  // loaded appearance, the appearance itself.
  const vision::AppearanceModel& skeletalAppearance() const { return skeletal_appearance_; }
  const ObserverOptions& options() const { return options_; }

 private:
  // A frame's voxels at one detail, and the failure test's one-Gaussian L/N on the same voxels.
  struct Detailed {
    VoxelSummary voxels;
    double single = 0;
  };
  static double singleGaussianLogLikelihood(const VoxelSummary& voxels);
  Detailed detailedVoxels(const Voxels& voxels, int block) const;  // the summary of `block`³ blocks
  // Every k-th voxel, standing for itself and the k − 1 after it (their weights summed); no
  // one-Gaussian L/N (`single` stays 0: only the voxels a fit ends on need it).
  Detailed everyKthVoxel(const VoxelSummary& voxels, int k) const;
  const Detailed& detailed(Detail detail);  // builds search_ on the frame's first search
  const Detailed& searchStarts();  // a recovery's ranking voxels, built on the frame's first recovery
  // The iterations of one fit: which starts go how far, on which voxels.
  struct Schedule {
    // The iterations before `end` (from the level before's end) fit these voxels, each standing for
    // `stride` of the fit's detail: blob EM's min_count is multiplied by it. (A search's own voxels,
    // every search_stride-th, are its detail: there min_count stays as it was measured.)
    struct Level {
      std::uint32_t end;
      const Detailed* voxels;
      std::uint32_t stride;
    };
    std::uint32_t keep = UINT32_MAX;  // starts kept after prune_after iterations (≥ the starts: no pruning)
    std::uint32_t prune_after = 0;
    std::vector<Level> levels;  // the last on the fit's own voxels
    std::uint32_t iterations() const { return levels.back().end; }
  };
  // What a schedule ended with: every start's score and D_KL (ObserverOptions), the chosen start
  // and its fit.
  struct Chosen {
    std::vector<double> score, divergence;
    std::uint32_t start = 0;
    const blob_em::HypothesisFit* fit = nullptr;
  };
  // Sizes the fitter for `hypotheses` starts and `voxels` voxels (keeping what it holds if it is).
  void sizeFitter(std::uint32_t hypotheses, std::size_t voxels);
  void writeVoxels(const Detailed& voxels);  // into the fitter, unless they are there already
  // F_h of every pose, written as the fitter's initial blobs (their weights times 1 − π₀).
  std::vector<std::vector<Blob>> placeStarts(const std::vector<Eigen::VectorXd>& poses);
  // EM iterations [from, to) of the fitter's first `hypotheses` slots, each on its level's
  // voxels. Null when a start has to go on to the next level's voxels but its blobs cannot start
  // EM again.
  const blob_em::BlobFitResult* iterate(const Schedule& schedule, std::uint32_t from, std::uint32_t to, std::uint32_t hypotheses);
  // The schedule from the initial blobs placeStarts wrote; nullopt when a start that had to go on
  // could not (its blobs cannot start EM again) or the best start after pruning is not usable
  // (no finite score), and the caller fits every start the whole way on the fit's own voxels.
  std::optional<Chosen> runSchedule(const Schedule& schedule, const std::vector<std::vector<Blob>>& starts);

  const body::BodyModel& subject_;
  vision::AppearanceModel appearance_;
  vision::AppearanceModel skeletal_appearance_;  // learned in step with appearance_: one blob for each of its blobs
  blob_em::BlobFitter& fitter_;
  ObserverOptions options_;
  blob_em::FitOptions fit_options_;
  bool loaded_ = false;            // a frame holding a body is loaded
  Detailed full_, summary_;  // its voxels; their summary (fit_block > 1)
  Detailed starts_, coarse_;  // every starts_stride-th, coarse_stride-th of kFrame's voxels (strides > 1)
  // The search's (search_stride > 1), taken from full_ (the voxels in their order) on the frame's
  // first search: most frames never search, and a copy of every other voxel and its
  // one-Gaussian fit on every frame would be wasted.
  Detailed search_, search_starts_;  // search_starts_: every search_starts_stride-th of search_'s voxels
  bool search_built_ = false, search_starts_built_ = false;
  const Detailed* written_ = nullptr;  // which of them is in the fitter's buffer
};

}  // namespace pirouette::tracking
