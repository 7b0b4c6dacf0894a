// Sub-commands of the one CLI. Each lives in tools/cmd_<name>.cpp, parses its own
// options with cxxopts and calls the library; none does work of its own.
#pragma once

namespace sq::cli {

// argv[0] is the sub-command name. Return the process exit status.
int render(int argc, char** argv);
int info(int argc, char** argv);
int import_weights(int argc, char** argv);
int train(int argc, char** argv);
int eval(int argc, char** argv);
int predict(int argc, char** argv);
int agreement(int argc, char** argv);
int inspect(int argc, char** argv);
int score(int argc, char** argv);
int bench(int argc, char** argv);
int sensitivity(int argc, char** argv);
int allocate(int argc, char** argv);
int compare_maps(int argc, char** argv);
int codesign(int argc, char** argv);
int pareto(int argc, char** argv);
int export_model(int argc, char** argv);
int csim(int argc, char** argv);
int rtlsim(int argc, char** argv);
int synth_rtl(int argc, char** argv);
int seu(int argc, char** argv);
int study(int argc, char** argv);

}  // namespace sq::cli
