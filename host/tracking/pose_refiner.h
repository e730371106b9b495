#pragma once
// Articulated EM: the pose q that best explains a frame's voxels by the appearance model's
// blobs placed at q, L(q) = Σ_i ln(Σ_j π_j N(x_i; μ_j(q), Σ_j(q)) N(c_i; ν_j, Λ_j) + π₀ u).
//
// Why: the search's starts are cluster centres placed by the hull's centroid, and a centre's
// angles are not the subject's; blob EM from such a start moves the blobs, not the pose, and
// the particles seeded there inherit its error (on CMU 60_12 the pelvis 10 cm low, and the
// appearance learned at those poses kept it there). Here the blobs stay on the skeleton.
//
// One round: the E-step's responsibilities r_ij at q; the M-step fits q to each blob's voxel
// mean x̄_j = Σ_i r_ij x_i / N_j by minimising Σ_j N_j |x̄_j − μ_j(q)|² in the metric Σ_j(q)⁻¹
// (body/point_fit.h, a few LM steps); then, because EM crawls where blobs overlap (~5 mm of
// a 10 cm offset per round), the step is stretched ×2, ×4 while L grows (monotone: ×1 is
// kept unless a longer step is better). CPU, on about `max_voxels` of the frame's voxels
// taken evenly.
//
// With the body file's layout (an appearance not learned yet) the lean stays as the pose has it:
// root pitch and roll, and the DOFs of the spine (the segments from the root to the head), even
// outside their bounds. The hand-set layout centred every blob on its bone, and could not tell a
// lean, forward or sideways, from where a torso's volume lies around the spine. (The measured
// layout puts the abdomen 1.6 cm in front of it; freeing the lean with it, test phrase 0:150,
// seeds 1–3, 8 refined search starts on every voxel, gave 81.2 / 84.9 / 82.6 mm average max-joint but 37.4–37.8 mean joint, against
// 91.2 / 98.1 / 81.9 and 33.5–36.0 held, so the hold stays.) Measured on the studio's test phrase: the appearance learned at the true
// poses puts the abdomen's blob 4.6 cm and the pelvis's 2 cm in front of the spine; with the lean
// free, the layout's optimum there tilted the pelvis ~22° forward with the spine bent back to its
// bound, and the tracker found that pose at frame 0, learned its appearance there and kept the
// tilt (the abdomen joint 60 mm off all along; 36 mm with the lean held). Once learned, the
// appearance has the volume where it lies, and the lean is refined with everything else.
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "tracking/blob_observer.h"
#include "vision/appearance.h"

namespace pirouette::tracking {

// The limbs: the subtrees that hang off the spine (the segments from the root to the "head"),
// with the pose entries of their DOFs and the appearance blobs on their segments. For the
// built-in body: the two arms and the two legs. None when the model has no head.
struct Limb {
  std::vector<int> entries;  // pose vector indices
  std::vector<int> blobs;    // appearance blob indices
};

struct RefineOptions {
  int rounds = 10;
  int steps = 5;              // LM steps per M-step
  int max_voxels = 3000;      // every ⌊n / max_voxels⌋-th of the frame's n voxels (all when fewer): under twice this many
  double outlier_weight = 0.05;
  // searchLimbs: every ⌊n / limb_voxels⌋-th of the refinement's n voxels (all when fewer), so
  // under twice this many (~1200 of a CMU frame's ~3700). Measured on the CMU takes with the cluster
  // centres as the only candidates (150 frames, seeds 1–6, average max-joint mm): 3000 gave 172 /
  // 225 / 184 (60_12, 94_13, 135_04), 1500 165 / 232 / 180, 1000 163 / 238 / 143 — level, and 1000
  // the cheapest (the search 4.9 → 1.9 ms a frame on the test phrase).
  int limb_voxels = 1000;
  // The hull's ghosts (refine() only; searchLimbs ignores them). A voxel no blob holds within
  // ghost_sigma (Mahalanobis) but every camera sees a blob behind or in front of within
  // ghost_sigma is a ghost of the pose's own hull: it takes no responsibility from the blobs,
  // and its density is that of the best blob's ghost_sigma shell. 0: every voxel is the body's.
  // Needs Voxels::camera_centres.
  // Why: four cameras carve ~35 % more hull than eight (CMU 94_13, frames 0/50/100: 11 446 /
  // 11 863 / 11 357 voxels against 8 385 / 8 959 / 8 489 with the ring8 rig), and at the true
  // poses of 94_13 (frames 40–59) the refinement turns the shoulder line 15–28° with four
  // cameras, −8° to 1° with eight. Measured at the true poses (`blobs SEQ --frames 40:60 --refine`,
  // the joints' mean shift, mm, for 60_12 / 94_13 / 135_04 / the test phrase): 0 gives 16.9 /
  // 28.9 / 23.1 / 18.6; 1.5 5.8 / 21.1 / 21.1 / 10.0; 1.75 9.2 / 20.7 / 19.1 / 8.8; 2 10.5 /
  // 23.2 / 18.2 / 8.2; 2.5 11.5 / 26.6 / 19.7 / 15.7. Tracking with 1.75 (VLMM, 150 frames,
  // seeds 1–6, average max-joint mm) was worse but on 135_04: 60_12 180.8 against 166.9, 94_13
  // 82.0 against 71.8, 135_04 166.4 against 174.2 (the kick lost at one seed of six, not two),
  // the test phrase 78.3 against 69.5 and the whole phrase 87.5 against 82.8. On the test phrase
  // its first 13 frames were 26–38 mm (mean joint 12–18) against 53–74 (20–33); from frame 13
  // (a foot's tip 83 mm off) the error grew. Hence 0. Tried and worse: ghosts in the limb search
  // too (seeds 1–3: 213 / 83 / 409 / 111 mm); a ghost at the outliers' density (295 / 218 / 622
  // / 250); at the shell's density without its colour (184 / 89 / 227 / 77).
  // 1.25 since the layout follows the subject (body/body_model.h), with silhouette_pull 1.5: the
  // rays that pass no blob pull back the limbs whose voxels a wrong pose takes as ghosts. At the
  // true poses (frames 0:60, 60_12 / 94_13 / 135_04 / the test phrase) the joints then move 11.5 /
  // 16.8 / 18.1 / 14.1 mm against 17.4 / 22.1 / 20.3 / 17.8 without ghosts. Tracking (VLMM, 150
  // frames, average max-joint mm, seeds 1–3 unless said; 60_12 / 94_13 / 135_04 / test phrase):
  //   no ghosts, pull 1 (before)          141.2 / 55.9 / 88.3 / 57.6 (seeds 1–6 146.5 / 55.8 / 88.1 / 57.7)
  //   1.75, pull 1                        169.6 / 53.3 / 85.5 / 51.2 (60_12's forearms lost)
  //   2.5, pull 1                         163.7 / 53.7 / 86.3 / 56.3
  //   1.75, pull 2 / 3                    153.2 / 55.9 / 78.4 / 46.8; 158.9 / 61.9 / 233.2 / 50.1
  //   1.5, pull 2 / 1.5                   145.9 / 52.0 / 79.5 / 45.8; 144.6 / 51.7 / 76.1 / 45.4
  //   1.25, pull 1 / 2                    138.9 / 50.1 / 75.9 / 50.2; 124.4 / 50.1 / 79.2 / 49.5
  //   1, pull 1.5 / 2                     123.4 / 52.8 / 83.8 / 55.0; 127.6 / 54.2 / 85.3 / 55.3
  //   1.25, pull 1.5 (the defaults)       124.4 / 49.5 / 76.4 / 49.0; seeds 1–6 132.5 / 49.5 / 77.6 /
  //                                       49.5, the whole phrase (seeds 1–3) 56.0 against 65.1
  // No pull without ghosts helped as much (pull 2: 60_12 143.3, the test phrase 56.8). Cost: none
  // measurable (94_13 seed 1, alternated: 34.2, 35.8 fps without, 34.0, 37.4 with).
  double ghost_sigma = 1.25;
  // The silhouettes: a pose whose blobs leave part of the cameras' silhouettes uncovered explains
  // less of what they saw. Every ⌊n / limb_voxels⌋-th voxel's ray from every camera (the hull
  // projects onto the silhouettes) is missed when it passes no blob within silhouette_sigma
  // (Mahalanobis). A pose's score is L − silhouette_weight · (the share of rays missed): the
  // refinement accepts a step only when it raises the score, and the limb search and the ranking
  // of a search's refined starts go by it. With silhouette_pull, each missed ray also pulls the
  // blob it passes nearest toward its nearest point in the refinement's M-step, as that many of
  // the E-step's voxels would. 0: by L alone. Needs Voxels::camera_centres.
  // Why: the voxels' L does not see a limb hidden in the hull's ghosts or the torso. At the tracked
  // poses of CMU 94_13 and 135_04 (seed 1, the run's own appearance, a tracker without this term)
  // L is above the truth's at 146 and 108 frames of 150, but the truth misses fewer rays at 126
  // and 148 (every 15th frame: 2–5 % against 3–13 %). It does not move the optimum nearer the
  // truth (`blobs SEQ --frames 40:60 --refine` at the true poses: the joints shift 17.7 / 31.4 /
  // 25.7 mm on 60_12 / 94_13 / 135_04 against 16.9 / 28.9 / 23.1 without it; the test phrase's
  // frames 0–9 13.7 against 17.5); it brings wrong limbs back (tests/cli/blobs_test.cc).
  // Measured (VLMM, 150 frames, seeds 1–6, average max-joint mm; 60_12 / 94_13 / 135_04 / the
  // test phrase / the whole phrase):
  //   without                      166.9 / 71.8 / 174.6 / 69.5 / 82.4
  //   weight 2, pull 1 (defaults)  150.6 / 69.5 / 119.3 / 57.6 / 65.1 (135_04's kick kept at every seed)
  //   weight 1, pull 1             164.0 / 70.5 / 135.9 / 58.4 / 68.5
  //   weight 4, pull 1             174.9 / 71.5 / 203.1 / 56.4 / 64.2
  //   weight 2, pull 2             156.6 / 68.8 / 149.0 / 56.1 / 66.7
  //   weight 2, pull 1, a pulled step that did not gain ending the refinement (no fallback to the
  //   voxels' step): 159.6 / 75.4 / 187.9 / 57.4 / 60.8; pull 2 so: 159.4 / 87.8 / 171.0 / 55.8 / 60.5
  // Seeds 1–3 (without: 168.5 / 71.8 / 230.8 / 68.9): weight 4 without pulls 171.0 / 72.6 / 141.9
  // / 67.0; weight 10 without pulls 239.7 / 72.8 / 176.4 / 66.3; weight 10 in the searches only
  // 172.2 / 71.5 / 295.8 / 69.6. Pulling toward the ray's voxel rather than its nearest point, or
  // pulling the blob nearest the voxel, tracked worse on the first seeds and was not finished.
  // Cost: the estimate's median 8.5 → 10.1 ms a frame on 94_13 (seeds 1–3 side by side, 33.4–37.4
  // fps → 30.9–33.9).
  // (The table above predates the fitted layout. With it, no ghosts and pull 1, weight 1 / 3 gave
  // 159.9 / 57.8 / 91.7 / 60.9 and 142.5 / 55.3 / 88.5 / 59.1, seeds 1–3, against 141.2 / 55.9 /
  // 88.3 / 57.6 at 2. The pull is 1.5 since the ghosts: ghost_sigma has why. With the ghosts and
  // that pull, weight 3 gave 151.7 / 49.3 / 77.2 / 49.2, sigma 1.5 148.2 / 50.4 / 71.3 / 54.2,
  // sigma 2.5 140.9 / 66.3 / 93.5 / 57.9, against 124.4 / 49.5 / 76.4 / 49.0 at weight 2, sigma 2.)
  double silhouette_weight = 2;
  double silhouette_sigma = 2;
  double silhouette_pull = 1.5;
};

class PoseRefiner {
 public:
  PoseRefiner(const body::BodyModel& subject, const vision::AppearanceModel& appearance, const Voxels& voxels,
              RefineOptions options);
  // The refiner keeps references to the subject and the appearance: temporaries would dangle.
  PoseRefiner(body::BodyModel&&, const vision::AppearanceModel&, const Voxels&, RefineOptions) = delete;
  PoseRefiner(const body::BodyModel&, vision::AppearanceModel&&, const Voxels&, RefineOptions) = delete;

  // `score`, when given, gets the returned pose's score(): L, less the silhouettes' term.
  Eigen::VectorXd refine(Eigen::VectorXd pose, double* score = nullptr) const;
  // A search over the limbs, one at a time (limbs() below): each limb's angles are set to
  // those of whichever of `candidates` (full poses; only their limb angles are read) gives
  // the highest L, the pose's own among them. Why: articulated EM only climbs, and cannot lift
  // an arm out of the torso's voxels or swap a leg it holds bent for the straight one; the
  // tracker gives the behaviour model's cluster centres and its heaviest particles here
  // (tracker.h, limb_search).
  // Only the limb's blobs move, so each candidate's L costs the limb's blobs per voxel, not
  // every blob's.
  Eigen::VectorXd searchLimbs(Eigen::VectorXd pose, const std::vector<Eigen::VectorXd>& candidates) const;
  // L(q) per voxel used.
  double logLikelihood(const Eigen::VectorXd& pose) const;
  // The share of the silhouettes' rays (RefineOptions::silhouette_weight) no blob meets at q; 0
  // when the refiner has no cameras (none given, or silhouette_weight and ghost_sigma both 0).
  double silhouetteMiss(const Eigen::VectorXd& pose) const;
  // L(q) − silhouette_weight · silhouetteMiss(q) (L with silhouette_weight 0).
  double score(const Eigen::VectorXd& pose) const;

 private:
  struct Placed;
  Placed place(const Eigen::VectorXd& pose) const;
  // L at the placed blobs; with `means`/`counts`, also the E-step's x̄_j and N_j.
  double expect(const Placed& placed, std::vector<Eigen::Vector3d>* means, std::vector<double>* counts) const;
  // A block of voxels' sums for expect(), which shares the blocks among threads.
  struct Sums {
    double log_likelihood = 0;
    std::vector<Eigen::Vector3d> means;  // Σ_i r_ij x_i
    std::vector<double> counts;          // Σ_i r_ij
  };
  void expectBlock(const Placed& placed, std::size_t begin, std::size_t end, bool with_means, Sums& sums) const;
  // Voxel i's log density terms ln π_j N(x_i; μ_j, Σ_j) N(c_i; ν_j, Λ_j) of blob j.
  double logTerm(const Placed& placed, std::size_t i, std::size_t j) const;
  // Whether a voxel outside every blob's ghost_sigma shell, at W_j (x − μ_j) from blob j, is in
  // the placed blobs' own hull: every camera sees a blob's shell along its ray through the voxel.
  bool isGhost(const Placed& placed, const std::vector<Eigen::Vector3d>& whitened) const;
  // The silhouettes (RefineOptions::silhouette_weight): the rays from every camera through every
  // limb_stride_-th voxel (silhouette voxel v, camera c: ray v · cameras + c).
  std::size_t rayVoxels() const;
  struct RaySums {
    std::size_t missed = 0;
    std::vector<Eigen::Vector3d> pulls;  // Σ over the rays pulling blob j of their points nearest it
    std::vector<double> pulled;          // how many rays pull blob j
  };
  void meetRaysBlock(const Placed& placed, std::size_t begin, std::size_t end, RaySums& sums, bool with_pulls) const;
  // The share of the rays no blob meets; with `means` and `counts` (the E-step's x̄_j and N_j)
  // and silhouette_pull, each missed ray also pulls the blob it passes nearest toward it.
  double meetRays(const Placed& placed, std::vector<Eigen::Vector3d>* means, std::vector<double>* counts) const;
  // Marks in `met` the rays one of `blobs` meets (those marked already are not tested again).
  void markMetRays(const Placed& placed, const std::vector<int>& blobs, std::vector<char>& met) const;
  // How many rays neither `met` marks nor one of `blobs` meets; `open` lists the silhouette
  // voxels with a ray `met` does not mark.
  std::size_t raysLeft(const Placed& placed, const std::vector<int>& blobs, const std::vector<char>& met,
                       const std::vector<std::size_t>& open) const;

  const body::BodyModel& subject_;
  const vision::AppearanceModel& appearance_;
  RefineOptions options_;
  std::vector<Eigen::Vector3d> positions_, colours_;
  std::vector<Eigen::Vector3d> cameras_;  // the cameras' centres, with ghost_sigma or silhouette_weight > 0
  std::size_t limb_stride_ = 1;           // searchLimbs' and the silhouettes' voxels: every limb_stride_-th of positions_
  bool silhouettes_ = false;              // silhouette_weight > 0 and the cameras known
  std::vector<double> colour_terms_;  // voxel i, blob j at i·blobs + j: ln π_j + ln N(c_i; ν_j, Λ_j), π with the outliers' share out
  double log_outlier_ = 0;
  std::vector<int> held_;  // pose entries the refinement leaves: the lean, while the appearance is the layout
  std::vector<Limb> limbs_;
};

// The pose entries of the lean: root pitch and roll, and the DOFs of the segments from the root
// to the one named "head" (none beyond the root's when the model has no head).
std::vector<int> leanEntries(const body::BodyModel& body);

// The limbs of `body` (Limb above).
std::vector<Limb> limbs(const body::BodyModel& body, const vision::AppearanceModel& appearance);

}  // namespace pirouette::tracking
