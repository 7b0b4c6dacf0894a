// Synthetic SPEED-layout dataset rendered (`spacequant render`, docs/data.md; "synth"
// in this project means logic synthesis, export/rtl/synth.h).
//
// A Tango-like spacecraft (body box, one solar panel on a boom on +x, three antennas
// of different lengths, a bright star-tracker block; 7 boxes, 42 faces, 84 triangles,
// no symmetry) is rendered by a z-buffered triangle rasterizer with 2x2 supersampling,
// flat Lambertian shading from a random sun direction plus ambient light, per-face
// albedo (and a cell grid on the panel's front), an optional Earth-like background,
// near-Gaussian sensor noise (sum of four uniforms), and written as grayscale JPEG.
//
// Output layout (SPEED): DIR/train.json, DIR/test.json (both labeled),
// DIR/images/{train,test}/imgNNNNNN.jpg (numbered 1..N for train, N+1..N+M for test,
// so names are unique across splits), DIR/camera.json (SPEED+ keys), and
// DIR/synth.json (the options used).
//
// Conventions are those of data/pose.h: label q rotates body into camera,
// p_cam = R(q) p_body + t; the body origin is the centre of the body box.
//
// Randomness: image i of split s draws everything from its own generator seeded by
// (seed, s, i), so the output is byte-identical for a seed whatever --threads is.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/camera.h"
#include "data/pose.h"

namespace sq {

struct RenderOptions {
  std::string out_dir;                    // --out (required)
  int count = 0;                          // --count: training images (required, >= 1)
  int test_count = -1;                    // --test-count: test images; -1 = count / 10
  int width = 1920, height = 1200;        // --size WxH: the SPEED camera resized to it
  uint64_t seed = 0;                      // --seed
  double min_distance = 3.0;              // --distance MIN,MAX (metres, |t| uniform; MIN >= 2)
  double max_distance = 40.0;
  // --orientation-spread DEG: 180 = uniform on SO(3); otherwise q = q_d (x) nominal with
  // q_d drawn uniformly (Haar measure) from the rotations of angle <= DEG: axis uniform
  // on the sphere, angle with density proportional to sin^2(angle/2) on [0, DEG].
  double orientation_spread_deg = 180.0;
  // Attitude the spread is measured from. Identity: the camera looks at the body's -z
  // face, panel to the right of the image (+x), antennas reaching towards the camera.
  Eigen::Quaterniond nominal = Eigen::Quaterniond::Identity();
  double background_prob = 0.3;           // --background: fraction with an Earth background
  double noise_sigma = 3.0;               // --noise: sensor noise std deviation, gray levels
  int jpeg_quality = 95;                  // --jpeg-quality (1..100)
  int threads = 0;                        // --threads: worker threads; 0 = all cores
  bool force = false;                     // --force: write into a non-empty out_dir
  bool progress = true;                   // progress bar on stderr
};

// Throws sq::Error naming the CLI flag and the allowed range for the first bad option.
void validate(const RenderOptions& o);

// Everything that varies between images; render_image is a pure function of it.
struct RenderScene {
  Pose pose;                                    // body -> camera (the label)
  Eigen::Vector3d sun = Eigen::Vector3d(0, 0, -1);  // unit, camera frame, towards the sun
  double ambient = 0.06;                        // fraction of light reaching unlit faces
  double exposure = 1.0;                        // overall brightness factor
  bool background = false;                      // Earth-like background (else black space)
  double noise_sigma = 0.0;                     // gray levels
  uint64_t seed = 0;                            // drives background and noise
};

// Split ids used in the per-image seed.
enum class RenderSplit : uint64_t { Train = 0, Test = 1 };

// The per-image generator seed for (seed, split, index).
uint64_t render_image_seed(uint64_t seed, RenderSplit split, int index);

// Draws image `index`'s scene from its own seed: attitude (see orientation_spread_deg),
// distance uniform in [MIN, MAX] along the ray through a uniformly drawn pixel that keeps
// the projected body origin one projected model radius (clamped to 5%..45% of the image
// size) from the border, sun direction uniform on the sphere with z <= 0.3 (mostly from
// behind the camera), ambient 0.04..0.10, exposure 0.9..1.4, background with
// probability background_prob. The attitude and position do not depend on --size.
RenderScene sample_scene(const RenderOptions& o, const Camera& cam, RenderSplit split, int index);

// Renders a grayscale CV_8UC1 image of cam.width x cam.height. `mask`, when given,
// receives CV_8UC1 spacecraft coverage (0..255; > 0 where any of the pixel's 2x2
// subsamples hits the spacecraft), independent of background and noise.
cv::Mat render_image(const Camera& cam, const RenderScene& scene, cv::Mat* mask = nullptr);

// Renders the whole dataset described by `o` (validated first).
void render_dataset(const RenderOptions& o);

// The spacecraft model, body frame, metres.
struct SpacecraftMesh {
  struct Face {
    Eigen::Vector3d normal;  // outward unit normal
    float albedo;            // 0..1
    bool panel_cells;        // solar-cell grid texture
  };
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<int, 3>> triangles;
  std::vector<int> triangle_face;  // index into faces, per triangle
  std::vector<Face> faces;
  double radius = 0;  // max |vertex|: the model fits in a ball of this radius about the origin
};
const SpacecraftMesh& spacecraft_mesh();
// The mesh vertices (for tests that project the model with a label pose).
std::vector<Eigen::Vector3d> spacecraft_points();

}  // namespace sq
