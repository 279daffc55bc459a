// Benchmark harness: ns per Pinocchio constrained-dynamics call over a set of states.
// usage: pinocchio_harness SPEC.txt STATES.bin N_STATES CALLS [METHOD]
// METHOD 0 (default): constraintDynamics (proximal, sparse Cholesky of the KKT system);
// METHOD 1: the KKT path a user writes with Pinocchio's forwardDynamics(q, v, tau, J, gamma):
//   per call forwardKinematics (second order, zero acceleration), computeJointJacobians, the
//   world-aligned point Jacobians J = J1 - J2 and drift gamma = a1 - a2 of each closure, then
//   forwardDynamics (CRBA, nonlinear effects, dense Cholesky of J M^-1 J^T).
// SPEC.txt (written by scdd.benchmark) describes the model line by line:
//   J parent type(R|P|T|F) ax ay az  px py pz  R00 .. R22     a joint
//   B joint mass cx cy cz I00 .. I22                          a body appended to a joint
//   A idx_v armature
//   G gx gy gz
//   C joint1 p1(3) R1(9) joint2 p2(3) R2(9)                   a CONTACT_3D constraint
// STATES.bin: N_STATES rows of (q[nq], v[nv], tau[nv]) doubles. Prints "median min max" ns;
// with CALLS = 0 it prints the accelerations of the first state instead (a check of the model).
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/contact-dynamics.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>


#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace pin = pinocchio;

static pin::SE3 read_se3(std::istream &in)
{
    Eigen::Vector3d p;
    Eigen::Matrix3d R;
    in >> p[0] >> p[1] >> p[2];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) in >> R(r, c);
    return pin::SE3(R, p);
}

int main(int argc, char **argv)
{
    if (argc != 5 && argc != 6) {
        std::cerr << "usage: " << argv[0] << " SPEC.txt STATES.bin N_STATES CALLS [METHOD]\n";
        return 2;
    }
    pin::Model model;
    typedef pin::RigidConstraintModelTpl<double, 0> CM;
    typedef pin::RigidConstraintDataTpl<double, 0> CD;
    std::vector<CM, Eigen::aligned_allocator<CM>> cms;
    std::ifstream spec(argv[1]);
    std::string line;
    std::vector<std::string> deferred;
    std::vector<std::pair<pin::FrameIndex, pin::FrameIndex>> fr;  // closure point frames (KKT)
    while (std::getline(spec, line)) {
        std::istringstream in(line);
        std::string tag;
        in >> tag;
        if (tag == "J") {
            int parent;
            std::string type;
            Eigen::Vector3d ax;
            in >> parent >> type >> ax[0] >> ax[1] >> ax[2];
            pin::SE3 place = read_se3(in);
            std::string name = "j" + std::to_string(model.njoints);
            if (type == "R") model.addJoint(parent, pin::JointModelRevoluteUnaligned(ax), place, name);
            else if (type == "P") model.addJoint(parent, pin::JointModelPrismaticUnaligned(ax), place, name);
            else if (type == "T") model.addJoint(parent, pin::JointModelTranslation(), place, name);
            else model.addJoint(parent, pin::JointModelFreeFlyer(), place, name);
        } else if (tag == "B") {
            int j;
            double m;
            Eigen::Vector3d c;
            Eigen::Matrix3d I;
            in >> j >> m >> c[0] >> c[1] >> c[2];
            for (int r = 0; r < 3; ++r)
                for (int k = 0; k < 3; ++k) in >> I(r, k);
            model.appendBodyToJoint(j, pin::Inertia(m, c, I), pin::SE3::Identity());
        } else if (tag == "A" || tag == "G" || tag == "C") {
            deferred.push_back(line);  // after all joints exist
        }
    }
    for (const std::string &l : deferred) {
        std::istringstream in(l);
        std::string tag;
        in >> tag;
        if (tag == "A") {
            int i;
            double a;
            in >> i >> a;
            model.armature[i] = a;
        } else if (tag == "G") {
            in >> model.gravity.linear()[0] >> model.gravity.linear()[1] >> model.gravity.linear()[2];
        } else {
            int j1, j2;
            in >> j1;
            pin::SE3 p1 = read_se3(in);
            in >> j2;
            pin::SE3 p2 = read_se3(in);
            cms.push_back(CM(pin::CONTACT_3D, model, j1, p1, j2, p2, pin::LOCAL));
            const std::string n = "c" + std::to_string(cms.size());
            const pin::FrameIndex f1 = model.addFrame(pin::Frame(n + "a", j1, p1, pin::OP_FRAME));
            const pin::FrameIndex f2 = model.addFrame(pin::Frame(n + "b", j2, p2, pin::OP_FRAME));
            fr.emplace_back(f1, f2);
        }
    }
    pin::Data data(model);
    std::vector<CD, Eigen::aligned_allocator<CD>> cds;
    for (const CM &cm : cms) cds.push_back(CD(cm));
    pin::initConstraintDynamics(model, data, cms, cds);
    pin::ProximalSettings prox(1e-14, 1e-12, 200);
    const int ns = std::atoi(argv[3]), calls = std::atoi(argv[4]), method = argc > 5 ? std::atoi(argv[5]) : 0;
    const int nc = 3 * (int)fr.size();
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(nc, model.nv), J6a(6, model.nv), J6b(6, model.nv);
    Eigen::VectorXd gamma(nc), zero = Eigen::VectorXd::Zero(model.nv);
    auto kkt = [&](const Eigen::VectorXd &q, const Eigen::VectorXd &v, const Eigen::VectorXd &tau)
        -> const Eigen::VectorXd & {
        pin::forwardKinematics(model, data, q, v, zero);
        pin::computeJointJacobians(model, data);
        for (size_t c = 0; c < fr.size(); ++c) {
            J6a.setZero();
            J6b.setZero();
            pin::updateFramePlacement(model, data, fr[c].first);
            pin::updateFramePlacement(model, data, fr[c].second);
            pin::getFrameJacobian(model, data, fr[c].first, pin::LOCAL_WORLD_ALIGNED, J6a);
            pin::getFrameJacobian(model, data, fr[c].second, pin::LOCAL_WORLD_ALIGNED, J6b);
            J.middleRows(3 * c, 3) = J6a.topRows(3) - J6b.topRows(3);
            gamma.segment(3 * c, 3) =
                pin::getFrameClassicalAcceleration(model, data, fr[c].first, pin::LOCAL_WORLD_ALIGNED).linear() -
                pin::getFrameClassicalAcceleration(model, data, fr[c].second, pin::LOCAL_WORLD_ALIGNED).linear();
        }
        return pin::forwardDynamics(model, data, q, v, tau, J, gamma, 0.0);
    };
    const int row = model.nq + 2 * model.nv;
    std::vector<double> st((size_t)ns * row);
    std::ifstream bin(argv[2], std::ios::binary);
    bin.read(reinterpret_cast<char *>(st.data()), (std::streamsize)(st.size() * sizeof(double)));
    if (!bin) {
        std::cerr << "cannot read " << ns << " states from " << argv[2] << "\n";
        return 1;
    }
    std::vector<Eigen::VectorXd> Q, V, T;
    for (int i = 0; i < ns; ++i) {
        const double *s = st.data() + (size_t)i * row;
        Q.push_back(Eigen::Map<const Eigen::VectorXd>(s, model.nq));
        V.push_back(Eigen::Map<const Eigen::VectorXd>(s + model.nq, model.nv));
        T.push_back(Eigen::Map<const Eigen::VectorXd>(s + model.nq + model.nv, model.nv));
    }
    if (calls == 0) {  // check mode: the accelerations of the first state
        Eigen::VectorXd a = method == 1 ? kkt(Q[0], V[0], T[0])
                                        : pin::constraintDynamics(model, data, Q[0], V[0], T[0], cms, cds, prox);
        for (int k = 0; k < model.nv; ++k) std::printf("%.17g\n", a[k]);
        return 0;
    }
    std::vector<double> t(15);
    double sink = 0;
    for (int r = 0; r < 15; ++r) {
        auto t0 = std::chrono::steady_clock::now();
        for (int i = 0; i < calls; ++i) {
            const int k = i % ns;
            sink += method == 1 ? kkt(Q[k], V[k], T[k])[0]
                                : pin::constraintDynamics(model, data, Q[k], V[k], T[k], cms, cds, prox)[0];
        }
        t[r] = std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count() / calls;
    }
    std::sort(t.begin(), t.end());
    std::printf("%.1f %.1f %.1f\n", t[7], t[0], t[14]);
    if (sink == 12345.678) std::printf("%g\n", sink);
    return 0;
}
