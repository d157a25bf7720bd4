// pyrotsph: fix rotsph/gravity (see docs/fix_rotsph_gravity.md).
#include "fix_rotsph_gravity.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "modify.h"
#include "platform.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>
#include <limits>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Softening;

FixRotSPHGravity::FixRotSPHGravity(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  scalar_flag = 1;
  extscalar = 1;
  vector_flag = 1;
  size_vector = 9;
  extvector = 0;
  global_freq = 1;
  energy_global_flag = 1;    // fix_modify energy yes adds the potential energy to thermo pe
  dynamic_group_allow = 1;
  restart_global = 1;    // the atom count of the last evaluation: a resumed held field continues as it would have

  auto value = [&](int &i, const char *key) -> const char * {
    if (i + 1 >= narg) error->all(FLERR, "fix rotsph/gravity: keyword '{}' is missing its value", key);
    return arg[++i];
  };
  auto number = [&](int &i, const char *key) {
    const char *v = value(i, key);
    if (!utils::is_double(v)) error->all(FLERR, "fix rotsph/gravity: '{}' needs a number, got '{}'", key, v);
    return std::strtod(v, nullptr);
  };
  auto integer = [&](int &i, const char *key) {
    const char *v = value(i, key);
    if (!utils::is_integer(v)) error->all(FLERR, "fix rotsph/gravity: '{}' needs an integer, got '{}'", key, v);
    return std::atol(v);
  };
  bool every_set = false, reuse_set = false;
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "theta") {
      opt.theta = number(i, "theta");
      if (!(opt.theta > 0.0)) error->all(FLERR, "fix rotsph/gravity: theta must be > 0, got {}", opt.theta);
    } else if (k == "order") {
      const long o = integer(i, "order");
      if (o != 0 && o != 2 && o != 3)
        error->all(FLERR, "fix rotsph/gravity: order must be 0 (monopole), 2 (quadrupole) or 3 (octupole), got {}", o);
      opt.order = (int) o;
    } else if (k == "soften") {
      const std::string v = value(i, "soften");
      if (v == "sph") opt.soft = Softening::Spline;
      else if (v == "sphere") opt.soft = Softening::Sphere;
      else if (v == "none") opt.soft = Softening::None;
      else error->all(FLERR, "fix rotsph/gravity: unknown softening '{}' (sph, sphere, none)", v);
    } else if (k == "G") {
      G = number(i, "G");
      if (!(G > 0.0) || !std::isfinite(G)) error->all(FLERR, "fix rotsph/gravity: G must be > 0, got {}", G);
    } else if (k == "every") {
      const long n = integer(i, "every");
      if (n < 1) error->all(FLERR, "fix rotsph/gravity: 'every' must be >= 1, got {}", n);
      every = (int) n;
      every_set = true;
    } else if (k == "reuse") {
      reuse = number(i, "reuse");
      if (!(reuse >= 0.0) || !std::isfinite(reuse))
        error->all(FLERR, "fix rotsph/gravity: 'reuse' must be a time >= 0 s, got {}", reuse);
      reuse_set = true;
    } else if (k == "extrapolate") {
      const std::string v = value(i, "extrapolate");
      if (v == "yes") extrapolate = true;
      else if (v == "no") extrapolate = false;
      else error->all(FLERR, "fix rotsph/gravity: 'extrapolate' must be yes or no, got '{}'", v);
    } else if (k == "method") {
      const std::string v = value(i, "method");
      if (v == "tree") direct = false;
      else if (v == "direct") direct = true;
      else error->all(FLERR, "fix rotsph/gravity: unknown method '{}' (tree, direct)", v);
    } else if (k == "leaf") {
      const long n = integer(i, "leaf");
      if (n < 1 || n > 1024) error->all(FLERR, "fix rotsph/gravity: 'leaf' must be 1..1024, got {}", n);
      opt.leaf_size = (int) n;
    } else if (k == "held") {
      held_time = number(i, "held");
      const long n = integer(i, "held");
      held_energy = number(i, "held");
      if (!std::isfinite(held_time) || n < 0 || !std::isfinite(held_energy))
        error->all(FLERR, "fix rotsph/gravity: 'held' needs a time [s], an atom count >= 0 and an energy [J]");
      held_count = n;
      held_pending = true;
    } else
      error->all(FLERR, "fix rotsph/gravity: unknown keyword '{}' (theta, order, soften, G, every, reuse, extrapolate, method, leaf, held)", k);
  }
  if (held_pending && (!(reuse > 0.0) || extrapolate))
    error->all(FLERR, "fix rotsph/gravity: 'held' needs 'reuse' (a time) and 'extrapolate no'");
  if (every_set && reuse_set)
    error->all(FLERR, "fix rotsph/gravity: use either 'every' (steps) or 'reuse' (time), not both");
  if (extrapolate && !(every > 1 || reuse > 0.0))
    error->all(FLERR, "fix rotsph/gravity: 'extrapolate yes' needs 'reuse' or 'every' (a held field)");
  tree = PyroSPH::GravityTree(opt);
  if (every > 1 || reuse > 0.0) cache_name = std::string("rotsph_gacc_") + id;
}

// The cached accelerations live in a per-atom array, so they migrate with the atoms between
// evaluations. Fixes may not be created in another fix's constructor.
void FixRotSPHGravity::post_constructor()
{
  if (cache_name.empty()) return;
  int flag, cols;
  const int want = extrapolate ? CACHE_X : 3;
  if (atom->find_custom(cache_name.c_str(), flag, cols) < 0)
    modify->add_fix(fmt::format("{}_CACHE all property/atom d2_{} {}", id, cache_name, want));
  else if (cols != want)
    error->all(FLERR, "fix rotsph/gravity: its per-atom cache '{}' has {} columns, 'extrapolate {}' needs {}",
               cache_name, cols, extrapolate ? "yes" : "no", want);
}

int FixRotSPHGravity::setmask() { return POST_FORCE | MIN_POST_FORCE; }

void FixRotSPHGravity::init()
{
  if (!atom->rmass_flag)
    error->all(FLERR, "fix rotsph/gravity needs per-atom masses (atom_style sphere, which has rmass)");
  if (opt.soft != Softening::None && !atom->radius_flag)
    error->all(FLERR, "fix rotsph/gravity: softening '{}' needs per-atom radii (atom_style sphere); "
                      "use 'soften none' for point masses",
               opt.soft == Softening::Spline ? "sph" : "sphere");
}

void FixRotSPHGravity::setup(int)
{
  if (keep_pending) {
    keep_pending = false;    // the field of this instance's last evaluation, as it stands
  } else if (held_pending) {
    // the field held by the run this one continues (its cache restored into the per-atom
    // array): used until it is due, or at once re-evaluated if the group's atoms changed
    held_pending = false;
    last_time = held_time;
    last_count = held_count;
    epot = held_energy;
    last_step = update->ntimestep;
  } else {
    last_step = -1;    // always evaluate at the start of a run (atoms may have changed in between)
  }
  post_force(0);
}

// fix_modify ID keep: only a held field (reuse, no extrapolation) that this instance evaluated
int FixRotSPHGravity::modify_param(int narg, char **arg)
{
  if (strcmp(arg[0], "keep") != 0) return 0;
  (void) narg;
  keep_pending = reuse > 0.0 && !extrapolate && !cache_name.empty() && last_step >= 0;
  return 1;
}

void FixRotSPHGravity::min_setup(int vflag) { setup(vflag); }
void FixRotSPHGravity::min_post_force(int vflag) { post_force(vflag); }

double FixRotSPHGravity::now() const
{
  return update->atime + (double) (update->ntimestep - update->atimestep) * update->dt;
}

bool FixRotSPHGravity::due() const
{
  if (last_step < 0 || cache_name.empty()) return true;
  if (reuse > 0.0) return now() - last_time >= reuse * (1.0 - 1e-12);
  return update->ntimestep - last_step >= every;
}

void FixRotSPHGravity::post_force(int)
{
  bool now_due = due();
  if (!now_due && !cache_name.empty()) {
    // a held field is stale once atoms leave the group (mergers, deletions): a survivor's new
    // mass times its old acceleration no longer sums to zero momentum
    bigint mine = 0, all = 0;
    for (int i = 0; i < atom->nlocal; i++)
      if (atom->mask[i] & groupbit) mine++;
    MPI_Allreduce(&mine, &all, 1, MPI_LMP_BIGINT, MPI_SUM, world);
    now_due = all != last_count;
  }
  if (now_due) evaluate();
  apply();
}

// Gather all group atoms on every rank, build the tree, evaluate the local group atoms.
void FixRotSPHGravity::evaluate()
{
  const double t0 = MPI_Wtime(), c0 = platform::cputime();
  int nmine = 0;
  const int n = gather_sources(nmine);
  last_sources = n;
  last_mine = nmine;
  // sources are ordered by (Morton key, atom ID): the same tree on any number of ranks
  tree.load(n, gathered.data(), GATHER_W);
  const bool held = !cache_name.empty();
  // the tree has its own copy: with a held field the records go before the nodes are made
  if (held) std::vector<double>().swap(gathered);
  tree.build_nodes();
  const double t1 = MPI_Wtime(), c1 = platform::cputime();
  walk(nmine);
  const double t2 = MPI_Wtime(), c2 = platform::cputime();

  sum_results(nmine, n);
  double tl[4] = {t1 - t0, t2 - t1, c1 - c0, c2 - c1}, ta[4];
  MPI_Allreduce(tl, ta, 4, MPI_DOUBLE, MPI_MAX, world);
  t_build = ta[0];
  t_walk = ta[1];
  c_build = ta[2];
  c_walk = ta[3];

  bigint count = 0, mine = nmine;
  MPI_Allreduce(&mine, &count, 1, MPI_LMP_BIGINT, MPI_SUM, world);
  // a rate of change across a merger would mix the masses before and after it (its sum over
  // the group would no longer be zero momentum): after one, the rates start again from 0
  // (a fresh fix, last_count -1: the atoms' own flags, 0 from a data file, kept in a restart file)
  if (held) {
    store_cache(last_count < 0 || count == last_count);
    // held in the per-atom cache until the next evaluation: the tree and the field's buffers
    // go back (at 100k particles on 2 ranks, ~25 MB per rank), so that they do not add to what
    // the rest of the run and the Python side between runs hold
    tree.release();
    for (auto *v : {&acc, &pot}) std::vector<double>().swap(*v);
    std::vector<int>().swap(local_idx);
  }
  last_count = count;
  last_step = update->ntimestep;
  last_time = now();
  nevals++;
}

// Every rank gets the records (x y z m h ID) of all group atoms, in rank order, in gathered;
// returns their number, nmine: this rank's. Each rank writes its own records in place, where the
// all-gather puts them (no separate send buffer, no copy into separate arrays).
int FixRotSPHGravity::gather_sources(int &nmine)
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  double **x = atom->x;
  const double *rmass = atom->rmass;
  const double *radius = atom->radius_flag ? atom->radius : nullptr;
  const tagint *tag = atom->tag;

  nmine = 0;
  for (int i = 0; i < nlocal; i++)
    if (mask[i] & groupbit) nmine++;
  const int nprocs = comm->nprocs;
  counts.resize(nprocs);
  displs.resize(nprocs);
  int nw = GATHER_W * nmine;
  MPI_Allgather(&nw, 1, MPI_INT, counts.data(), 1, MPI_INT, world);
  long long total = 0;
  for (int p = 0; p < nprocs; p++) {
    displs[p] = (int) total;
    total += counts[p];
  }
  if (total > (long long) std::numeric_limits<int>::max())
    error->all(FLERR, "fix rotsph/gravity: too many atoms ({}) for the gathered buffer", total / GATHER_W);
  const int n = (int) (total / GATHER_W);
  gathered.resize((size_t) total);
  int k = 0;
  double *mine = gathered.data() + displs[comm->me];
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    double *b = mine + (size_t) GATHER_W * k++;
    b[0] = x[i][0];
    b[1] = x[i][1];
    b[2] = x[i][2];
    b[3] = rmass[i];
    b[4] = radius ? radius[i] : 0.0;
    b[5] = (double) tag[i];    // exact below 2^53
  }
  MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, gathered.data(), counts.data(), displs.data(), MPI_DOUBLE,
                 world);
  return n;
}

// The field (acc, pot; without G) at this rank's nmine sources, by the tree or directly.
void FixRotSPHGravity::walk(int nmine)
{
  const int first = displs[comm->me] / GATHER_W;
  local_idx.resize(nmine);
  for (int j = 0; j < nmine; j++) local_idx[j] = first + j;
  if (direct) {
    acc.resize(3 * (size_t) nmine);
    pot.resize(nmine);
    tree.direct_at_sources(nmine, local_idx.data(), acc.data(), pot.data());
  } else {
    // with a held field the tree goes after this evaluation: its walk's scratch can go first
    tree.field_at_sources(nmine, local_idx.data(), acc, pot, !cache_name.empty());
  }
}

// The accelerations times G; the total potential energy and the interactions per atom (sums
// over the ranks; n sources in all).
void FixRotSPHGravity::sum_results(int nmine, int n)
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  const double *rmass = atom->rmass;
  double loc[4] = {0.0, 0.0, 0.0, (double) nmine}, all[4];
  int k = 0;
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    loc[0] += 0.5 * G * rmass[i] * pot[k];
    for (int d = 0; d < 3; d++) acc[3 * k + d] *= G;
    k++;
  }
  if (!direct) {
    loc[1] = tree.stats().nodes_per_target * nmine;
    loc[2] = tree.stats().pairs_per_target * nmine;
  } else {
    loc[2] = (double) nmine * (n > 0 ? n - 1 : 0);
  }
  MPI_Allreduce(loc, all, 4, MPI_DOUBLE, MPI_SUM, world);
  epot = all[0];
  nodes_per = all[3] > 0 ? all[1] / all[3] : 0.0;
  pairs_per = all[3] > 0 ? all[2] / all[3] : 0.0;
}

// The accelerations into the per-atom cache (used until the next evaluation).
void FixRotSPHGravity::store_cache(bool same_atoms)
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  int flag, cols;
  const int ic = atom->find_custom(cache_name.c_str(), flag, cols);
  if (ic < 0) error->all(FLERR, "fix rotsph/gravity: its per-atom cache '{}' has gone", cache_name);
  double **cache = atom->darray[ic];
  const double t = now();
  int k = 0;
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    double *c = cache[i];
    if (extrapolate) {
      // the rate of change from this atom's previous evaluation (its own time: atoms that
      // migrate, arrive from a restart file or were never evaluated carry theirs); none yet: 0
      const double span = t - c[6];
      const bool valid = same_atoms && c[7] == 1.0;
      for (int d = 0; d < 3; d++)
        if (valid && span > 0.0) c[3 + d] = (acc[3 * k + d] - c[d]) / span;
        else if (!valid) c[3 + d] = 0.0;
      c[6] = t;
      c[7] = 1.0;
    }
    for (int d = 0; d < 3; d++) c[d] = acc[3 * k + d];
    k++;
  }
}

void FixRotSPHGravity::apply()
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  const double *rmass = atom->rmass;
  double **f = atom->f;
  if (cache_name.empty()) {
    int k = 0;
    for (int i = 0; i < nlocal; i++) {
      if (!(mask[i] & groupbit)) continue;
      for (int d = 0; d < 3; d++) f[i][d] += rmass[i] * acc[3 * k + d];
      k++;
    }
    return;
  }
  int flag, cols;
  const int ic = atom->find_custom(cache_name.c_str(), flag, cols);
  if (ic < 0) error->all(FLERR, "fix rotsph/gravity: its per-atom cache '{}' has gone", cache_name);
  double **cache = atom->darray[ic];
  if (extrapolate) {
    // linear in time from the last evaluation: a held field lags a body that turns, and its
    // torque spins it up (+0.24 % of L in 7,000 s of a collapse held 2 s at a time); the
    // extrapolated field follows it to second order
    const double t = now();
    for (int i = 0; i < nlocal; i++)
      if (mask[i] & groupbit) {
        const double *c = cache[i];
        const double tau = c[7] == 1.0 ? t - c[6] : 0.0;
        for (int d = 0; d < 3; d++) f[i][d] += rmass[i] * (c[d] + c[3 + d] * tau);
      }
    return;
  }
  for (int i = 0; i < nlocal; i++)
    if (mask[i] & groupbit)
      for (int d = 0; d < 3; d++) f[i][d] += rmass[i] * cache[i][d];
}

void FixRotSPHGravity::write_restart(FILE *fp)
{
  if (comm->me != 0) return;
  const double v[1] = {(double) last_count};
  const int size = sizeof(v);
  fwrite(&size, sizeof(int), 1, fp);
  fwrite(v, sizeof(double), 1, fp);
}

void FixRotSPHGravity::restart(char *buf)
{
  last_count = (bigint) ((double *) buf)[0];
}

// Total gravitational potential energy of the group [J] at the last evaluation (pairs counted
// once, self-energies excluded).
double FixRotSPHGravity::compute_scalar() { return epot; }

// 1 evaluations so far, 2 multipole interactions per atom, 3 direct pairs per atom,
// 4 gather + tree build wall time [s], 5 walk wall time [s], 6 and 7 the same as CPU time of
// the process [s] (last evaluation, slowest rank), 8 the time of the field held [s], 9 its
// group atom count (-1 before any evaluation): with the scalar, what `held` takes
double FixRotSPHGravity::compute_vector(int i)
{
  switch (i) {
    case 0: return (double) nevals;
    case 1: return nodes_per;
    case 2: return pairs_per;
    case 3: return t_build;
    case 4: return t_walk;
    case 5: return c_build;
    case 6: return c_walk;
    case 7: return last_time;
    default: return (double) last_count;
  }
}

double FixRotSPHGravity::memory_usage()
{
  // what an evaluation holds (with a held field, only while it runs): the gathered records, the
  // tree's sources (5 doubles and an index each) and nodes, the field of this rank's atoms
  const double n = (double) last_sources, nmine = (double) last_mine;
  return n * (GATHER_W + 5) * sizeof(double) + n * 4.0 + (double) tree.stats().nnodes * 256.0 +
         nmine * 4.0 * sizeof(double);
}
