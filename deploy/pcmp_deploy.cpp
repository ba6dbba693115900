// Closed loop of a P-CMP skill in C++: the AOTInductor package of pcmp_torch's safe fused control step
// (P-AFO + P-DMP + P-TP + compliant controller + FEL + torque/rate limits, one call per period) against
// a MuJoCo plant through MuJoCo's C API, with the plant-side own-model compensation and actuator clipping
// of pcmp_torch.sim.MujocoPlant. Every buffer is allocated before the loop.
//
//   pcmp_deploy MANIFEST OUT_DIR
//
// MANIFEST (written by pcmp_torch.deploy beside the package; its docstring, "The manifest") holds, one
// entry per line, "key value..." with numbers in round-trip decimal: first "pcmp_torch-deploy-manifest 1",
// then package, robot, n_dof, model, own_model, compensation, dt, steps, omega, leader_phase, learning,
// qpos, qvel, faults (a file of injected measurement faults, or "none"), "offset NAME START LENGTH" for each
// position the loop uses in the step's buffers (meas.u, meas.q, meas.qd, flags.learn, flags.active,
// out.tau_u, counters.*), and "arg NAME DTYPE NDIM SHAPE... VALUES..." for each tensor argument of the step,
// in call order. Buffers and positions are found by name.
// The faults file (pcmp_torch.safety.fault_schedule, pcmp_torch.safety.FAULTS) holds steps x 2 int64: per step
// a fault code and the entry of [u, q, qd] it corrupts: 1 NaN, 2 inf, 3 1e6 at that entry; 4 the position and
// velocity sensors repeat their last reading (stuck); 5 the leader's input is missing; 6 the robot's state is
// late (missing). A missing value is handed to the step as NaN, as a real loop hands it a dropped or late
// packet: the safe step then holds (pcmp_torch.safety). No file: no fault.
// OUT_DIR receives q.bin (steps x n float64, the joint positions after each step), tau.bin (steps x n, the
// step's tau_u), step_ns.bin and iter_ns.bin (int64 wall-clock of the step call and of the whole loop
// iteration), step_cpu_ns.bin (the calling thread's CPU time in the step call: the cost without time spent
// descheduled on a loaded machine) and events.txt: the step's counters (every "counters.*" offset of the
// manifest), the actuator saturations, the injected faults by kind and the overruns (iterations longer than
// the control period dt).
//
// This is also the shape of a real-time callback: fill meas (u, q, qd) and flags, call the package,
// read tau_u from out (see README, "Deployment").

#include <c10/core/CPUAllocator.h>
#include <mujoco/mujoco.h>
#include <torch/csrc/inductor/aoti_package/model_package_loader.h>
#include <torch/torch.h>

#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <unordered_map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

// CPU allocator that recycles freed blocks by size. The compiled step allocates the same intermediates
// at every call; after the first call they all come from the pool, so the loop does no heap allocation
// for tensor data (glibc's aligned allocation path otherwise costs several microseconds per step).
class PoolAllocator final : public c10::Allocator {
 public:
  static constexpr size_t kHeader = 64;  // keeps the 64-byte alignment of c10's own CPU allocator

  c10::DataPtr allocate(size_t n) override {
    void* base = nullptr;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto& blocks = free_[n];
      if (!blocks.empty()) {
        base = blocks.back();
        blocks.pop_back();
      }
    }
    if (base == nullptr) {
      base = std::aligned_alloc(kHeader, kHeader + ((n + kHeader - 1) / kHeader) * kHeader);
      if (base == nullptr) throw std::bad_alloc();
      *static_cast<size_t*>(base) = n;
    }
    void* data = static_cast<char*>(base) + kHeader;
    return {data, base, &release, c10::Device(c10::DeviceType::CPU)};
  }

  c10::DeleterFnPtr raw_deleter() const override { return &release; }

  void copy_data(void* dest, const void* src, std::size_t count) const override { std::memcpy(dest, src, count); }

  static PoolAllocator& instance() {
    static PoolAllocator pool;
    return pool;
  }

 private:
  static void release(void* base) {
    PoolAllocator& pool = instance();
    std::lock_guard<std::mutex> lock(pool.mutex_);
    pool.free_[*static_cast<size_t*>(base)].push_back(base);
  }

  std::mutex mutex_;
  std::unordered_map<size_t, std::vector<void*>> free_;
};

constexpr const char* kFormat = "pcmp_torch-deploy-manifest";
constexpr int kVersion = 2;

struct Offset {
  int64_t start, length;
};

struct Manifest {
  std::map<std::string, std::vector<std::string>> fields;
  std::map<std::string, Offset> offsets;
  std::vector<std::string> names;  // the step's arguments, in call order
  std::vector<torch::Tensor> args;
};

Manifest read_manifest(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open " + path);
  Manifest init;
  std::string line, format;
  int version = 0;
  if (!std::getline(in, line) || !(std::istringstream(line) >> format >> version) || format != kFormat)
    throw std::runtime_error(path + ": not a " + std::string(kFormat) + " file");
  if (version != kVersion)
    throw std::runtime_error(path + ": manifest version " + std::to_string(version) + ", this loop reads " +
                             std::to_string(kVersion));
  while (std::getline(in, line)) {
    std::istringstream ss(line);
    std::string key;
    if (!(ss >> key)) continue;
    if (key == "offset") {
      std::string name;
      Offset o{};
      if (!(ss >> name >> o.start >> o.length)) throw std::runtime_error("malformed offset line: " + line);
      init.offsets[name] = o;
    } else if (key == "arg") {
      size_t ndim;
      std::string name, dtype;
      ss >> name >> dtype >> ndim;
      std::vector<int64_t> shape(ndim);
      for (auto& s : shape) ss >> s;
      auto dt = dtype == "f64" ? torch::kFloat64 : dtype == "i64" ? torch::kInt64 : torch::kBool;
      torch::Tensor t = torch::empty(shape, torch::TensorOptions().dtype(dt));
      int64_t n = t.numel();
      for (int64_t i = 0; i < n; ++i) {
        std::string v;
        ss >> v;
        if (dt == torch::kFloat64) t.data_ptr<double>()[i] = std::stod(v);
        else if (dt == torch::kInt64) t.data_ptr<int64_t>()[i] = std::stoll(v);
        else t.data_ptr<bool>()[i] = v == "1";
      }
      if (!ss) throw std::runtime_error("malformed arg line " + name);
      init.names.push_back(name);
      init.args.push_back(t);
    } else {
      std::string v;
      while (ss >> v) init.fields[key].push_back(v);
    }
  }
  return init;
}

const std::vector<std::string>& field(const Manifest& init, const std::string& key) {
  auto it = init.fields.find(key);
  if (it == init.fields.end()) throw std::runtime_error("manifest lacks " + key);
  return it->second;
}

Offset offset(const Manifest& init, const std::string& name, int64_t length) {
  auto it = init.offsets.find(name);
  if (it == init.offsets.end()) throw std::runtime_error("manifest lacks offset " + name);
  if (it->second.length != length)
    throw std::runtime_error("offset " + name + ": length " + std::to_string(it->second.length) + ", expected " +
                             std::to_string(length));
  return it->second;
}

torch::Tensor& arg(Manifest& init, const std::string& name) {
  for (size_t i = 0; i < init.names.size(); ++i)
    if (init.names[i] == name) return init.args[i];
  throw std::runtime_error("manifest lacks argument " + name);
}

mjModel* load(const std::string& path) {
  char err[1000] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof(err));
  if (!m) throw std::runtime_error("MuJoCo: " + std::string(err));
  return m;
}

template <typename T>
void write_bin(const std::string& path, const std::vector<T>& v) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(T)));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: pcmp_deploy MANIFEST OUT_DIR\n";
    return 2;
  }
  try {
    at::set_num_threads(1);
    c10::SetCPUAllocator(&PoolAllocator::instance(), /*priority=*/100);
    Manifest init = read_manifest(argv[1]);
    const std::string out_dir = argv[2];
    const double dt = std::stod(field(init, "dt")[0]);
    const int64_t steps = std::stoll(field(init, "steps")[0]);
    const double omega = std::stod(field(init, "omega")[0]);
    double leader_phase = std::stod(field(init, "leader_phase")[0]);
    const bool learning = field(init, "learning")[0] == "1";
    const std::string comp = field(init, "compensation")[0];

    // plant and the robot's own model (no joint damping or friction: a vendor's rigid-body model)
    mjModel* m = load(field(init, "model")[0]);
    m->opt.timestep = dt;
    m->opt.enableflags |= mjENBL_INVDISCRETE;
    mjData* d = mj_makeData(m);
    mjModel* own = load(field(init, "own_model")[0]);
    for (int i = 0; i < own->nv; ++i) own->dof_damping[i] = own->dof_frictionloss[i] = 0.0;
    own->opt.timestep = dt;
    mjData* od = mj_makeData(own);
    const int n = m->nu;
    if (std::stoi(field(init, "n_dof")[0]) != n)
      throw std::runtime_error("the skill's n_dof differs from the model's actuators");
    std::vector<int> qadr(n), vadr(n), oqadr(n), ovadr(n);
    for (int i = 0; i < n; ++i) {
      qadr[i] = m->jnt_qposadr[m->actuator_trnid[2 * i]];
      vadr[i] = m->jnt_dofadr[m->actuator_trnid[2 * i]];
      oqadr[i] = own->jnt_qposadr[own->actuator_trnid[2 * i]];
      ovadr[i] = own->jnt_dofadr[own->actuator_trnid[2 * i]];
    }
    const auto& qpos = field(init, "qpos");
    const auto& qvel = field(init, "qvel");
    if (static_cast<int>(qpos.size()) != m->nq || static_cast<int>(qvel.size()) != m->nv)
      throw std::runtime_error("qpos/qvel sizes differ from the model's");
    mj_resetData(m, d);
    for (int i = 0; i < m->nq; ++i) d->qpos[i] = std::stod(qpos[i]);
    for (int i = 0; i < m->nv; ++i) d->qvel[i] = std::stod(qvel[i]);
    mj_forward(m, d);

    // the step's tensor arguments in call order (written in place by the package), and the positions in
    // them, all by the manifest's names
    std::vector<torch::Tensor>& args = init.args;
    arg(init, "guard");  // the safe step (its guard state): refuse a plain one
    double* meas = arg(init, "meas").data_ptr<double>();
    bool* flags = arg(init, "flags").data_ptr<bool>();
    const double* out = arg(init, "out").data_ptr<double>();
    const int64_t* counters = arg(init, "counters").data_ptr<int64_t>();
    const Offset u_at = offset(init, "meas.u", 1), q_at = offset(init, "meas.q", n), qd_at = offset(init, "meas.qd", n);
    const Offset learn_at = offset(init, "flags.learn", 1), active_at = offset(init, "flags.active", n);
    const Offset tau_at = offset(init, "out.tau_u", n);
    std::vector<std::pair<std::string, int64_t>> event_at;  // the step's counters, by the manifest's names
    const std::string prefix = "counters.";
    for (const auto& [name, o] : init.offsets)
      if (name.rfind(prefix, 0) == 0) event_at.emplace_back(name.substr(prefix.size()), o.start);
    std::vector<int64_t> faults(static_cast<size_t>(2 * steps), 0);  // (code, entry) per step
    const std::string fault_file = field(init, "faults")[0];
    if (fault_file != "none") {
      std::ifstream fin(fault_file, std::ios::binary);
      fin.read(reinterpret_cast<char*>(faults.data()), static_cast<std::streamsize>(faults.size() * sizeof(int64_t)));
      if (!fin) throw std::runtime_error("faults: cannot read " + std::to_string(steps) + " x 2 int64 from " + fault_file);
    }
    const int64_t n_meas = 1 + 2 * static_cast<int64_t>(n);
    for (int64_t k = 0; k < steps; ++k)
      if (faults[2 * k] < 0 || faults[2 * k] > 6 || faults[2 * k + 1] < 0 || faults[2 * k + 1] >= n_meas)
        throw std::runtime_error("faults: step " + std::to_string(k) + " has an unknown code or entry");
    const char* fault_names[] = {"none", "nan", "inf", "spike", "stuck", "input_missing", "state_missing"};
    std::vector<int64_t> injected(7, 0);
    std::vector<double> stuck_reading(2 * static_cast<size_t>(n));
    bool stuck_held = false;
    int64_t overruns = 0;
    torch::inductor::AOTIModelPackageLoader loader(field(init, "package")[0], "model", /*run_single_threaded=*/true);
    {  // warm-up on copies (first-call initialisation, pool filling); the loop's buffers are untouched
      std::vector<torch::Tensor> scratch;
      for (const auto& a : args) scratch.push_back(a.clone());
      for (int i = 0; i < 10; ++i) loader.run(scratch);
    }

    std::vector<double> q_log(static_cast<size_t>(steps) * n), tau_log(static_cast<size_t>(steps) * n), total(n);
    std::vector<int64_t> step_ns(steps), iter_ns(steps), step_cpu_ns(steps);
    timespec c1{}, c2{};
    std::vector<bool> saturated(n, false);
    int64_t saturations = 0;
    const double two_pi = 2.0 * M_PI;
    using clock = std::chrono::steady_clock;
    for (int64_t k = 0; k < steps; ++k) {
      const auto t0 = clock::now();
      leader_phase = std::fmod(leader_phase + omega * dt, two_pi);
      meas[u_at.start] = std::cos(leader_phase);
      for (int i = 0; i < n; ++i) {
        meas[q_at.start + i] = d->qpos[qadr[i]];
        meas[qd_at.start + i] = d->qvel[vadr[i]];
        flags[active_at.start + i] = !saturated[i];
      }
      flags[learn_at.start] = learning;
      const int64_t code = faults[2 * k], entry = faults[2 * k + 1];
      injected[code] += 1;
      if (code >= 1 && code <= 3) {
        meas[entry == 0 ? u_at.start : entry <= n ? q_at.start + entry - 1 : qd_at.start + entry - 1 - n] =
            code == 1 ? NAN : code == 2 ? INFINITY : 1e6;
      } else if (code == 4) {  // the sensors repeat the reading they gave at the segment's first step
        for (int i = 0; i < n; ++i) {
          if (!stuck_held) stuck_reading[i] = meas[q_at.start + i], stuck_reading[n + i] = meas[qd_at.start + i];
          meas[q_at.start + i] = stuck_reading[i];
          meas[qd_at.start + i] = stuck_reading[n + i];
        }
      } else if (code == 5) {
        meas[u_at.start] = NAN;
      } else if (code == 6) {
        for (int i = 0; i < n; ++i) meas[q_at.start + i] = meas[qd_at.start + i] = NAN;
      }
      stuck_held = code == 4;
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
      const auto t1 = clock::now();
      loader.run(args);
      const auto t2 = clock::now();
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c2);
      // own-model compensation (pcmp_torch.sim.MujocoPlant.compensation_torque), then actuator clipping
      const double* tau_u = out + tau_at.start;
      for (int i = 0; i < n; ++i) total[i] = tau_u[i];
      if (comp != "none") {
        const bool full = comp == "full";
        for (int i = 0; i < n; ++i) {
          od->qpos[oqadr[i]] = d->qpos[qadr[i]];
          od->qvel[ovadr[i]] = full ? d->qvel[vadr[i]] : 0.0;
          od->qacc[ovadr[i]] = 0.0;
        }
        mj_inverse(own, od);
        for (int i = 0; i < n; ++i) total[i] = tau_u[i] + od->qfrc_inverse[ovadr[i]];
      }
      for (int i = 0; i < n; ++i) {
        const double lo = m->actuator_ctrlrange[2 * i], hi = m->actuator_ctrlrange[2 * i + 1];
        const double c = std::min(std::max(total[i], lo), hi);
        saturated[i] = c != total[i];
        saturations += saturated[i];
        d->ctrl[i] = c;
      }
      mj_step(m, d);
      for (int i = 0; i < n; ++i) {
        q_log[static_cast<size_t>(k) * n + i] = d->qpos[qadr[i]];
        tau_log[static_cast<size_t>(k) * n + i] = tau_u[i];
      }
      const auto t3 = clock::now();
      step_ns[k] = std::chrono::duration_cast<std::chrono::nanoseconds>(t2 - t1).count();
      iter_ns[k] = std::chrono::duration_cast<std::chrono::nanoseconds>(t3 - t0).count();
      step_cpu_ns[k] = (c2.tv_sec - c1.tv_sec) * 1000000000LL + (c2.tv_nsec - c1.tv_nsec);
      overruns += iter_ns[k] > static_cast<int64_t>(dt * 1e9);
    }
    write_bin(out_dir + "/q.bin", q_log);
    write_bin(out_dir + "/tau.bin", tau_log);
    write_bin(out_dir + "/step_ns.bin", step_ns);
    write_bin(out_dir + "/iter_ns.bin", iter_ns);
    write_bin(out_dir + "/step_cpu_ns.bin", step_cpu_ns);
    std::ofstream ev(out_dir + "/events.txt");
    for (const auto& [name, at] : event_at) ev << name << " " << counters[at] << "\n";
    ev << "saturations " << saturations << "\n";
    for (int c = 1; c < 7; ++c) ev << "injected_" << fault_names[c] << " " << injected[c] << "\n";
    ev << "overruns " << overruns << "\n";
    mj_deleteData(od);
    mj_deleteModel(own);
    mj_deleteData(d);
    mj_deleteModel(m);
  } catch (const std::exception& e) {
    std::cerr << "pcmp_deploy: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
