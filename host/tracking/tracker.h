#pragma once
// The per-frame tracker (paper §4–5): a SIR particle filter whose prior is the behaviour model
// and whose likelihood compares each particle's model blobs with the blobs fitted to the
// frame's coloured voxels.
//
// One frame:
//   1. observation: blob EM from H hypotheses — the last estimate and the clusters the VLMM
//      predicts next (§5.3) — keeps the best-fitting observed mixture G (blob j ↔ model blob j);
//   2. failure test: the fit's gain per voxel over one Gaussian for the whole hull (below);
//   3. particles: propagated (propagation.h, or a baseline's diffusion), model blobs F by
//      forward kinematics, D_KL(F‖G) for all of them in one batch (particle_kl), tempered
//      weights (resample.h), the estimate, systematic resampling;
//   4. appearance: during the first frames the blob fits at the estimated poses are kept; then
//      the appearance model learns colours and splits/merges its blobs (appearance.h), and the
//      skeletal appearance the refinements place with it (refine_layout_geometry).
//
// Which fit becomes G, and the failure test: blob_observer.h.
//
// Initialisation and recovery, without ground truth (§5.3): blob EM from every cluster's
// centre pose at several headings around the hull's centroid; the best starts are refined by
// articulated EM (pose_refiner.h) and ranked by their likelihood — on a frame lost while
// tracking, with the tracker's last estimate among them —; the particles are spread over the
// starts with a bias toward the best, and their VLMM states reset.
//
// The estimate: the weighted mean of the particles (yaw averaged on the circle) — the weights
// are tempered to a fixed effective sample size, which keeps them on one mode in practice —
// then refined by articulated EM on the frame's voxels, and a share of the particles moved
// onto it (refine_estimate; the paper stops at the mean).
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "core/random.h"
#include "core/timer.h"
#include "motion/motion_model.h"
#include "pipelines/blob_em/blob_em.h"
#include "pipelines/particle_kl/particle_kl.h"
#include "tracking/blob_observer.h"
#include "tracking/pose_refiner.h"
#include "tracking/propagation.h"
#include "vision/appearance.h"

namespace pirouette::tracking {

enum class FilterKind { kVlmm, kCondensation, kAnnealed };
FilterKind parseFilterKind(const std::string& text);  // vlmm | condensation | apf
std::string toString(FilterKind kind);

struct TrackerOptions {
  FilterKind filter = FilterKind::kVlmm;
  int particles = 1000;
  int layers = 5;               // annealed baseline
  double diffusion = 0.05;      // condensation/annealed: Gaussian sd per joint angle (rad)
  PropagationOptions propagation;
  ObserverOptions observation;  // blob EM, the failure test, the voxel size
  int hypotheses = 4;           // blob EM per frame: the estimate + VLMM predictions
  int search_headings = 8;      // initialisation/recovery: headings per cluster
  // Initialisation/recovery: the best starts refined by articulated EM (pose_refiner.h).
  // 24, not 8, since the measured layout (assets/body/default.body) and searches on every other
  // voxel (ObserverOptions::search_stride 2). With 8, the recovery from track_test.cc's jump
  // cut led with the arabesque turned around (refined L 5.95 against 5.85–5.88 for the best
  // starts at the right heading, 6.20 at the true pose: the starts fell short, not the
  // likelihood) and stayed ~1 m off; 16 recovered on every voxel (82.6 mm average max-joint
  // over the take) but not on every other one (514 mm); 24 and 32 do (79.4, 79.9). Stride 1:
  // CMU 94_13, seeds 1–3, 293, 267, 260 mm with 16 against 636, 617, 637 with 8 and 620, 611,
  // 606 with 32. Stride 2 with 24: 60_12 195, 141, 200; 94_13 261, 290, 261; 135_04 428, 455,
  // 337 (stride 1 with 16: 149, 141, 216; 293, 267, 260; 428, 433, 427).
  int refine_starts = 24;
  RefineOptions refine;
  // The estimate refined by articulated EM too, and a share of the particles moved onto it.
  // Measured on CMU 60_12, frames 0–39: VLMM max-joint error 143 → 97 mm, CONDENSATION
  // 139 → 94 mm (the refined estimate reported but not fed back: 134 and 124 mm).
  bool refine_estimate = true;
  double estimate_share = 0.1;
  // Before the frame's estimate is refined (so only with refine_estimate), each limb of it tries
  // the limb angles of every behaviour-model cluster centre and of the limb_particles heaviest
  // particles and keeps the likeliest (PoseRefiner::searchLimbs); and after a search has refined
  // its best starts, the search_limb_starts likeliest of them search their limbs among the
  // centres and are refined again. For every filter, as the baselines' searches start from the
  // same centres. Measured (VLMM, 150 frames, seeds 1–6, average max-joint mm; none / the
  // estimate's, with the centres / with the 16 heaviest particles too / and every one of a
  // search's 24 starts before its refinement / and the best 4 after it, the default):
  //   CMU 60_12   184 / 163 / 177 / 180 / 167
  //   CMU 94_13   276 / 238 / 234 / 158 / 142
  //   CMU 135_04  343 / 143 / 109 / 154 / 147 (each of the last three lost the kick at one seed
  //               in six, 325–392 mm; the other seeds 101–115)
  bool limb_search = true;
  int limb_particles = 16;
  int search_limb_starts = 4;
  // Every refinement and limb search (the estimate's and the search's) places the skeletal
  // appearance — the learned colours on the body file's geometry (BlobObserver::
  // skeletalAppearance) — instead of the learned one, whose geometry keeps the learning poses'
  // error. Neither optimum is the truth. At the true poses of CMU 94_13 (frames 40–59), the
  // refinement turns the shoulder line 15–27° with the run's learned appearance (to where the
  // tracked pose has it), 8–29° with the skeletal one learned at the true poses, within 5° with
  // the appearance learned at the true poses; on the studio's test phrase (0:10) the joints move
  // 17.5 mm with the skeletal, 2.0 with the learned, both learned at the true poses. Tracking from the
  // tracker's own poses, the skeletal one does better where the learned one lost a limb; it is
  // an empirical choice. false: the learned one, as G's blobs.
  // Measured (VLMM, 150 frames, seeds 1–6, average max-joint mm, the failure test's D_KL
  // threshold at 2; learned / skeletal; ObserverOptions::max_divergence has them at 2.5):
  //   CMU 60_12   167 / 167
  //   CMU 94_13   142 / 72 (every seed lost the left forearm at frames ~96–114 with the learned one)
  //   CMU 135_04  147 / 187 (the kick lost at 1 / 2 seeds of six; the other seeds 106–111 / 107–142)
  //   test phrase 0:150 (seeds 1–3) 81.0 / 68.0; the whole phrase 89.8 / 81.6
  bool refine_layout_geometry = true;
  double survival = 0.1;        // ρ: tempered weights keep ρ·N effective particles
  double max_beta = 200;
  int appearance_frames = 8;    // frames collected before the appearance is learned; 0: never (the refinement then holds the lean all along, pose_refiner.h)
  std::uint64_t seed = 1;
};

struct FrameEstimate {
  Eigen::VectorXd pose;
  int cluster = -1, state = -1;
  double fit_gain = 0;         // the failure test's statistic, nats per voxel
  // The failure test's other statistic: D_KL(F_h‖G_h) of the tracking fit's chosen start
  // (BlobFit::divergence); NaN on a frame that only searched (the first, or after a loss).
  double divergence = std::numeric_limits<double>::quiet_NaN();
  double log_likelihood = 0;   // the best fit's, per voxel
  bool lost = false;
  bool recovered = false;
  double effective_particles = 0;
  long long evaluations = 0;
  int voxels = 0;
  std::vector<ColourBlob> observed;  // G, in model-blob order
  std::vector<StageTiming> timings;
};

class Tracker {
 public:
  // `fitter` and `evaluator` are the blob EM and particle KL passes of one backend.
  Tracker(body::BodyModel subject, const motion::MotionModel& model, vision::AppearanceModel appearance,
          blob_em::BlobFitter& fitter, particle_kl::ParticleKl& evaluator, TrackerOptions options);

  FrameEstimate step(const Voxels& voxels);

  const vision::AppearanceModel& appearance() const { return observer_.appearance(); }
  // The appearance refinements place (refine_layout_geometry).
  const vision::AppearanceModel& refinementAppearance() const {
    return options_.refine_layout_geometry ? observer_.skeletalAppearance() : observer_.appearance();
  }
  const body::BodyModel& subject() const { return subject_; }

 private:
  // Blob EM from every cluster's pose at search_headings headings; the best starts refined
  // (and `tracked`, the pose the tracker had when a frame is lost while tracking, among them)
  // lead, and the particles are spread over the starts by rank.
  void search(const Voxels& voxels, const Eigen::VectorXd* tracked, FrameEstimate& out);
  // Refines the first `count` of `poses` in `order` and puts them first in `order`, best
  // likelihood first; returns how many.
  int refineBestStarts(const Voxels& voxels, std::vector<Eigen::VectorXd>& poses, std::vector<int>& order, int count) const;
  static void rankByLikelihood(std::vector<int>& order, const std::vector<double>& likelihood);
  void propagateAll();
  void evaluate(const std::vector<ColourBlob>& observed, int layer_count, FrameEstimate& out);
  void estimate(const Voxels& voxels, FrameEstimate& out);
  // Moves options_.estimate_share of the (resampled) particles to the pose, keeping their
  // velocities, clusters and VLMM states.
  void moveToEstimate(const Eigen::VectorXd& pose);
  // The limb search's candidates: every cluster centre, then the limb_particles heaviest particles.
  std::vector<Eigen::VectorXd> limbCandidates() const;
  void resample();

  body::BodyModel subject_;
  const motion::MotionModel& model_;
  BlobObserver observer_;
  particle_kl::ParticleKl& evaluator_;
  TrackerOptions options_;
  Propagator propagator_;
  Rng rng_;
  std::vector<Eigen::VectorXd> cluster_poses_;  // the cluster centres' poses, the limb search's first candidates

  std::vector<Particle> particles_;
  std::vector<double> weights_;
  Eigen::VectorXd last_pose_;
  int last_cluster_ = 0, last_state_ = 0;
  bool tracking_ = false;  // false: the next frame searches (first frame, or lost)
  bool ever_tracked_ = false;
  int frame_ = 0;
  // Appearance learning: the frames' voxels and estimated poses.
  std::vector<Voxels> learning_voxels_;
  std::vector<Eigen::VectorXd> learning_poses_;
};

}  // namespace pirouette::tracking
