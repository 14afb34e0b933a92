/**
 * @file io_fields.c
 * @brief The HDF5 names tables of io.h: particle fields <-> `/PartType0` datasets and
 * the `/Units` attribute names, shared by the reader (io_read.c) and writer (io_write.c).
 *
 * Layout: docs/formats.md §1–2 (what SWIFT's reader and writer and swiftsimio
 * need). The HDF5 names table below is the
 * C engine's only list of snapshot datasets; jaxsph/hdf5/layout.py keeps its own, and a test
 * compares the two through `refsph --list-fields`.
 */
#include "io_internal.h"

/** Unit exponents (U_M, U_L, U_t, U_I, U_T) of the quantities in the table. */
#define EXP_NONE {0, 0, 0, 0, 0}
#define EXP_LENGTH {0, 1, 0, 0, 0}
#define EXP_VELOCITY {0, 1, -1, 0, 0}
#define EXP_MASS {1, 0, 0, 0, 0}
#define EXP_ENERGY_PER_MASS {0, 2, -2, 0, 0}
#define EXP_DENSITY {1, -3, 0, 0, 0}
#define EXP_PRESSURE {1, -1, -2, 0, 0}
#define EXP_ACCELERATION {0, 1, -2, 0, 0}
#define EXP_POWER_PER_MASS {0, 2, -3, 0, 0}
#define EXP_FREQUENCY {0, 0, -1, 0, 0}

/**
 * The HDF5 names table: field <-> dataset (snapshot and IC names) <-> unit exponents
 * <-> description (<-> storage type). Rows, order, exponents and descriptions equal
 * jaxsph/hdf5/layout.py's
 * `HDF5_FIELDS` (tests/test_refsph.py compares `refsph --list-fields` with it).
 * Exponents are SWIFT's, the same in every dimension (a 1D density is still M L^-3).
 */
static const struct io_field io_fields[IO_FIELD_COUNT] = {
    [IO_FIELD_X] = {"x", "Coordinates", "Coordinates", 3, EXP_LENGTH, EXP_NONE,
                    "Co-moving positions of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_V] = {"v", "PredictedVelocities", "Velocities", 3, EXP_VELOCITY, EXP_NONE,
                    "Predicted velocities of the particles (what the density and force loops "
                    "read)", IO_TYPE_DOUBLE},
    [IO_FIELD_M] = {"m", "Masses", "Masses", 1, EXP_MASS, EXP_NONE, "Masses of the particles",
                    IO_TYPE_DOUBLE},
    [IO_FIELD_H] = {"h", "SmoothingLengths", "SmoothingLength", 1, EXP_LENGTH, EXP_NONE,
                    "Smoothing lengths h = 2 sigma of the kernel (Dehnen & Aly 2012); "
                    "support radius gamma_K h", IO_TYPE_DOUBLE},
    [IO_FIELD_U] = {"u", "InternalEnergies", "InternalEnergy", 1, EXP_ENERGY_PER_MASS, EXP_NONE,
                    "Specific internal energies of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_ID] = {"id", "ParticleIDs", "ParticleIDs", 1, EXP_NONE, EXP_NONE,
                     "Unique IDs of the particles", IO_TYPE_ID},
    /* Written only: the velocity at the snapshot time (formats.md §2): v in global mode,
     * the time-bin output velocity (timebins.md §7) with bins. */
    [IO_FIELD_V_SNAPSHOT] = {"v_snapshot", "Velocities", NULL, 3, EXP_VELOCITY, EXP_NONE,
                             "Peculiar velocities of the particles at the snapshot time",
                             IO_TYPE_DOUBLE},
    [IO_FIELD_RHO] = {"rho", "Densities", NULL, 1, EXP_DENSITY, EXP_NONE,
                      "Densities of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_PRESSURE] = {"pressure", "Pressures", NULL, 1, EXP_PRESSURE, EXP_NONE,
                           "Pressures P = (gamma - 1) rho u of the particles", IO_TYPE_DOUBLE},
    /* A = P / rho^gamma: M^(1 - gamma) L^(3 gamma - 1) t^-2. */
    [IO_FIELD_ENTROPY] = {"entropy", "Entropies", NULL, 1, EXP_PRESSURE, {-1, 3, 0, 0, 0},
                          "Entropic functions A = P / rho^gamma = (gamma - 1) u "
                          "rho^(1 - gamma) of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_A_HYDRO] = {"a_hydro", "Accelerations", NULL, 3, EXP_ACCELERATION, EXP_NONE,
                          "Hydrodynamic accelerations of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_U_DT] = {"u_dt", "InternalEnergyRates", NULL, 1, EXP_POWER_PER_MASS, EXP_NONE,
                       "Time derivatives du/dt of the specific internal energies",
                       IO_TYPE_DOUBLE},
    [IO_FIELD_H_DT] = {"h_dt", "SmoothingLengthRates", NULL, 1, EXP_VELOCITY, EXP_NONE,
                       "Time derivatives dh/dt of the smoothing lengths", IO_TYPE_DOUBLE},
    [IO_FIELD_V_SIG] = {"v_sig", "SignalVelocities", NULL, 1, EXP_VELOCITY, EXP_NONE,
                        "Maximal signal velocities of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_SOUNDSPEED] = {"soundspeed", "SoundSpeeds", NULL, 1, EXP_VELOCITY, EXP_NONE,
                             "Sound speeds c = sqrt(gamma P / rho) of the particles",
                             IO_TYPE_DOUBLE},
    [IO_FIELD_RHO_DH] = {"rho_dh", "DensitySmoothingLengthDerivatives", NULL, 1,
                         {1, -4, 0, 0, 0}, EXP_NONE,
                         "Derivatives d rho / d h of the densities with respect to h",
                         IO_TYPE_DOUBLE},
    [IO_FIELD_WCOUNT] = {"wcount", "WeightedNeighbourNumbers", NULL, 1, {0, -3, 0, 0, 0},
                         EXP_NONE, "Kernel number densities n = sum_j W(r_ij, h_i)",
                         IO_TYPE_DOUBLE},
    [IO_FIELD_WCOUNT_DH] = {"wcount_dh", "WeightedNeighbourNumberDerivatives", NULL, 1,
                            {0, -4, 0, 0, 0}, EXP_NONE,
                            "Derivatives d n / d h of the kernel number densities",
                            IO_TYPE_DOUBLE},
    [IO_FIELD_DIV_V] = {"div_v", "VelocityDivergences", NULL, 1, EXP_FREQUENCY, EXP_NONE,
                        "SPH velocity divergences of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_ROT_V] = {"rot_v", "VelocityCurls", NULL, 3, EXP_FREQUENCY, EXP_NONE,
                        "SPH velocity curls of the particles", IO_TYPE_DOUBLE},
    [IO_FIELD_F_GRADH] = {"f_gradh", "GradhTerms", NULL, 1, EXP_MASS, EXP_NONE,
                          "Grad-h terms f_i = phi_i (d rho_i / d h) / (1 + G_i), equations.md "
                          "section 3", IO_TYPE_DOUBLE},
    [IO_FIELD_BALSARA] = {"balsara", "BalsaraViscosities", NULL, 1, EXP_NONE, EXP_NONE,
                          "Balsara-weighted viscosity parameters alpha B_i", IO_TYPE_DOUBLE},
    [IO_FIELD_V_FULL] = {"v_full", "FullVelocities", NULL, 3, EXP_VELOCITY, EXP_NONE,
                         "Full-step velocities the kicks advance (timebins.md v-hat; equal to "
                         "the predicted ones between global steps)", IO_TYPE_DOUBLE},
    [IO_FIELD_U_FULL] = {"u_full", "FullInternalEnergies", NULL, 1, EXP_ENERGY_PER_MASS,
                         EXP_NONE,
                         "Full-step specific internal energies the kicks advance (timebins.md "
                         "u-hat)", IO_TYPE_DOUBLE},
    [IO_FIELD_TIME_BIN] = {"time_bin", "TimeBins", NULL, 1, EXP_NONE, EXP_NONE,
                           "Time bins of the particles: steps of 2^(bin+1) ticks (0: none yet)",
                           IO_TYPE_INT8},
};

/** Names of the five `/Units` attributes and the cgs unit each stands for. */
const char *const io_unit_attr_names[5] = {
    "Unit mass in cgs (U_M)",    "Unit length in cgs (U_L)",
    "Unit time in cgs (U_t)",    "Unit current in cgs (U_I)",
    "Unit temperature in cgs (U_T)",
};
const char *const io_unit_exp_names[5] = {"U_M exponent", "U_L exponent",
                                          "U_t exponent", "U_I exponent", "U_T exponent"};
const char *const io_unit_cgs_names[5] = {"g", "cm", "s", "A", "K"};

void io_units_default(struct io_units *u) {
  u->mass = u->length = u->time = u->current = u->temperature = 1.0;
}

const char *io_precision_name(int precision) {
  return precision == IO_PRECISION_FLOAT32 ? "float32" : "float64";
}

int io_is_restart_row(int k) {
  return k == IO_FIELD_V || (k > IO_FIELD_ID && k < IO_FIELD_COUNT && k != IO_FIELD_ENTROPY &&
                             k != IO_FIELD_V_SNAPSHOT);
}

const struct io_field *io_field_table(size_t *count) {
  if (count) *count = IO_FIELD_COUNT;
  return io_fields;
}

void io_field_exponents(const struct io_field *f, double gamma, double out[5]) {
  for (int k = 0; k < 5; k++) out[k] = f->exponent[k] + gamma * f->gamma_exponent[k];
}

void io_units_array(const struct io_units *u, double out[5]) {
  out[0] = u->mass;
  out[1] = u->length;
  out[2] = u->time;
  out[3] = u->current;
  out[4] = u->temperature;
}
