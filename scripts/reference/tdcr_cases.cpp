// tdcr-modeling's example robot (its c++/main.cpp: two segments of 0.2 m, E = 54 GPa, 10 disks
// each, pitch radius 10 mm, backbone radius 0.7 mm, tendons at 90, -30 and 210 deg) on the cases
// below, with its subsegment Cosserat-rod model and its Cosserat-rod model. One JSON line per
// case and model: the tip position, the model's own success flag and final residual (GSL's summed
// squared boundary error; the model calls itself successful below 1e-6), and the median wall time
// of repeated solves from its default start. Built against tdcr-modeling's sources by
// scripts/reference_tdcr.py; the output is committed in docs/references/tdcr-modeling.json.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include <Eigen/Dense>

#include "cosseratrodmodel.h"
#include "subsegmentcosseratrodmodel.h"

struct Case { const char *name; double q[6]; double f[3]; };

template <class Base>
struct Configured : Base {
    std::array<double, 2> p_length{{0.2, 0.2}};
    double p_E = 54e9;
    std::vector<Eigen::Vector3d> p_routing;
    std::array<int, 2> p_disks{{10, 10}};
    std::array<double, 2> p_radii{{10e-3, 10e-3}};
    double p_ro = 0.7e-3;
    Configured() {
        for (int s = 0; s < 2; ++s) {
            double r = p_radii[s];
            p_routing.push_back(Eigen::Vector3d(0, r, 0));
            p_routing.push_back(Eigen::Vector3d(r * std::cos(-M_PI / 6), r * std::sin(-M_PI / 6), 0));
            p_routing.push_back(Eigen::Vector3d(r * std::cos(7 * M_PI / 6), r * std::sin(7 * M_PI / 6), 0));
        }
    }
};

template <class M>
static void run(const char *model_name, const Case &c, int repeats) {
    Eigen::MatrixXd q(6, 1), frames;
    for (int i = 0; i < 6; ++i) q(i, 0) = c.q[i];
    Eigen::Vector3d f(c.f[0], c.f[1], c.f[2]), l = Eigen::Vector3d::Zero();
    std::vector<double> times;
    bool ok = false;
    for (int k = 0; k < repeats; ++k) {
        M fresh;  // each solve from the model's own default start, as main.cpp's single call
        fresh.setRobotParameters(fresh.p_length, fresh.p_E, fresh.p_routing, fresh.p_disks, fresh.p_radii, fresh.p_ro);
        auto t0 = std::chrono::steady_clock::now();
        ok = fresh.forwardKinematics(frames, q, f, l);
        times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        if (k == repeats - 1) {
            Eigen::Vector3d p = frames.block(0, frames.cols() - 1, 3, 1);
            std::sort(times.begin(), times.end());
            std::printf("{\"case\": \"%s\", \"model\": \"%s\", \"tensions\": [%g, %g, %g, %g, %g, %g], "
                        "\"tip_force\": [%g, %g, %g], \"success\": %s, \"residual\": %.6e, "
                        "\"tip\": [%.9f, %.9f, %.9f], \"time_median_s\": %.6f, \"repeats\": %d}\n",
                        c.name, model_name, c.q[0], c.q[1], c.q[2], c.q[3], c.q[4], c.q[5], c.f[0], c.f[1], c.f[2],
                        ok ? "true" : "false", fresh.getFinalResudial(), p(0), p(1), p(2), times[times.size() / 2],
                        repeats);
        }
    }
}

int main(int argc, char **argv) {
    int repeats = argc > 1 ? std::atoi(argv[1]) : 5;
    const Case cases[] = {
        {"example", {4, 0, 0, 0, 2, 0}, {0, 0, 0}},             // main.cpp's case
        {"example, tip force", {4, 0, 0, 0, 2, 0}, {0.05, -0.05, 0.02}},
        {"tip force only", {0, 0, 0, 0, 0, 0}, {0.1, 0, 0}},
    };
    for (const Case &c : cases) {
        run<Configured<SubsegmentCosseratRodModel>>("subsegment", c, repeats);
        run<Configured<CosseratRodModel>>("cosserat", c, repeats);
    }
    return 0;
}
