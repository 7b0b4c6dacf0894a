// Matrix-vector-activation unit (FINN's MVAU) and, with DEPTHWISE, the vector-vector
// unit of depthwise convolutions (VVAU), thresholds fused. One step a clock: step
// (nf, sf) multiplies SIMD columns of PE rows (MVAU: the SIMD input elements, shared
// by every PE; VVAU, SIMD 1: each PE its own channel's element) and accumulates; the
// last column fold (sf = SF - 1) thresholds the PE sums into one output word.
//   MVAU: an input vector is SF words, read at nf = 0 and kept for the other row folds;
//   VVAU: every step reads one word of PE channels (the depthwise window's order).
//   weights:    WEIGHT_FILE, NF SF words of PE x SIMD x W_BITS bits (PE-major: PE p's
//               SIMD weights at bits [p SIMD W_BITS, ...)), tile nf SF + sf; BIPOLAR:
//               one bit per weight, 1 for +1, 0 for -1.
//   thresholds: THRESHOLD_FILE, NF words of PE threshold words (sq_activate.v).
// Pipeline: issue (read the input, the weight memory), multiply-accumulate, threshold;
// the output word enters sq_out_stage two clocks after its last step issued.
`default_nettype none
module sq_mvau #(
  parameter integer DEPTHWISE = 0,
  parameter integer PE = 1,
  parameter integer SIMD = 1,
  parameter integer NF = 1,            // rows / PE
  parameter integer SF = 1,            // columns / SIMD
  parameter integer IN_BITS = 8,
  parameter integer IN_SIGNED = 0,
  parameter integer W_BITS = 8,        // 1 when BIPOLAR
  parameter integer BIPOLAR = 0,
  parameter integer ACC_BITS = 24,
  parameter integer LEVELS = 1,
  parameter integer T_BITS = 8,
  parameter integer OUT_BITS = 1,
  parameter integer OUT_OFFSET = 0,
  parameter WEIGHT_FILE = "weights.memh",
  parameter THRESHOLD_FILE = "thresholds.memh",
  parameter integer WEIGHTS_BLOCK_RAM = 0,    // ram_style of the weights: block (1) or distributed
  parameter integer THRESHOLDS_BLOCK_RAM = 0,
  parameter integer IN_W = (DEPTHWISE != 0 ? PE : SIMD) * IN_BITS   // derived: the input word
) (
  input  wire                   ap_clk,
  input  wire                   ap_rst_n,
  input  wire [IN_W-1:0]        in_tdata,
  input  wire                   in_tvalid,
  output wire                   in_tready,
  output wire [PE*OUT_BITS-1:0] out_tdata,
  output wire                   out_tvalid,
  input  wire                   out_tready,
  output wire                   stall_in,    // wants an input word, none there
  output wire                   stall_out    // would write a word, no room
);
  localparam integer WW = PE * SIMD * W_BITS;
  localparam integer TW = PE * (LEVELS * T_BITS + 1);
  localparam integer TILES = NF * SF;
  localparam integer TA = TILES > 1 ? $clog2(TILES) : 1;
  localparam integer NA = NF > 1 ? $clog2(NF) : 1;
  localparam integer SA = SF > 1 ? $clog2(SF) : 1;
  localparam integer PW = W_BITS + IN_BITS + 2;            // a product, signed
  localparam integer BIG = (PW > ACC_BITS ? PW : ACC_BITS);
  localparam integer NF_LAST_I = NF - 1, SF_LAST_I = SF - 1, TILE_LAST_I = TILES - 1;
  localparam [NA-1:0] NF_LAST = NF_LAST_I[NA-1:0];
  localparam [SA-1:0] SF_LAST = SF_LAST_I[SA-1:0];
  localparam [TA-1:0] TILE_LAST = TILE_LAST_I[TA-1:0];

  // Issue.
  reg [NA-1:0] nf;
  reg [SA-1:0] sf;
  reg [TA-1:0] tile;
  wire has_space;
  wire last = sf == SF_LAST;
  wire need_in = DEPTHWISE != 0 || nf == {NA{1'b0}};
  wire fire = (!need_in || in_tvalid) && (!last || has_space);
  assign in_tready = fire && need_in;
  assign stall_in = need_in && !in_tvalid;
  assign stall_out = last && !has_space && (!need_in || in_tvalid);
  wire [IN_W-1:0] x;
  generate
    if (DEPTHWISE != 0) begin : g_stream
      assign x = in_tdata;
    end else begin : g_reuse
      reg [IN_W-1:0] vector [0:SF-1];  // the input vector, reused by every row fold
      always @(posedge ap_clk)
        if (fire && need_in) vector[sf] <= in_tdata;
      assign x = need_in ? in_tdata : vector[sf];
    end
  endgenerate
  always @(posedge ap_clk) begin
    if (!ap_rst_n) begin
      nf <= {NA{1'b0}};
      sf <= {SA{1'b0}};
      tile <= {TA{1'b0}};
    end else if (fire) begin
      sf <= last ? {SA{1'b0}} : sf + 1'b1;
      if (last) nf <= nf == NF_LAST ? {NA{1'b0}} : nf + 1'b1;
      tile <= tile == TILE_LAST ? {TA{1'b0}} : tile + 1'b1;
    end
  end

  // Stage 1: the step's input word and weights.
  reg [IN_W-1:0] x1;
  wire [WW-1:0] w1;
  reg [NA-1:0] nf1;
  reg v1, first1, last1;
  sq_rom #(.WIDTH(WW), .DEPTH(TILES), .BLOCK_RAM(WEIGHTS_BLOCK_RAM), .FILE(WEIGHT_FILE)) weights (
    .ap_clk(ap_clk), .addr(tile), .data(w1));
  always @(posedge ap_clk) begin
    x1 <= x;
    nf1 <= nf;
    first1 <= sf == {SA{1'b0}};
    last1 <= last;
    v1 <= ap_rst_n && fire;
  end

  // Stage 2: multiply-accumulate; the thresholds of the row fold.
  reg [PE*ACC_BITS-1:0] acc;
  reg [PE*ACC_BITS-1:0] sum;
  wire [TW-1:0] t2;
  reg v2;
  sq_rom #(.WIDTH(TW), .DEPTH(NF), .BLOCK_RAM(THRESHOLDS_BLOCK_RAM), .FILE(THRESHOLD_FILE)) thresholds (
    .ap_clk(ap_clk), .addr(nf1), .data(t2));
  integer pe, s;
  reg signed [PW-1:0] wv, xv, product;
  // verilator lint_off UNUSED
  reg [BIG+PW-1:0] extended;
  // verilator lint_on UNUSED
  always @* begin
    sum = acc;
    for (pe = 0; pe < PE; pe = pe + 1) begin
      if (first1) sum[pe*ACC_BITS +: ACC_BITS] = {ACC_BITS{1'b0}};
      for (s = 0; s < SIMD; s = s + 1) begin
        if (BIPOLAR != 0)
          wv = w1[pe*SIMD + s] ? {{(PW-1){1'b0}}, 1'b1} : {PW{1'b1}};
        else
          wv = {{(PW-W_BITS){w1[(pe*SIMD + s)*W_BITS + W_BITS - 1]}}, w1[(pe*SIMD + s)*W_BITS +: W_BITS]};
        if (DEPTHWISE != 0)
          xv = {{(PW-IN_BITS){IN_SIGNED != 0 && x1[pe*IN_BITS + IN_BITS - 1]}}, x1[pe*IN_BITS +: IN_BITS]};
        else
          xv = {{(PW-IN_BITS){IN_SIGNED != 0 && x1[s*IN_BITS + IN_BITS - 1]}}, x1[s*IN_BITS +: IN_BITS]};
        product = wv * xv;
        extended = {{BIG{product[PW-1]}}, product};
        sum[pe*ACC_BITS +: ACC_BITS] = sum[pe*ACC_BITS +: ACC_BITS] + extended[ACC_BITS-1:0];
      end
    end
  end
  always @(posedge ap_clk) begin
    if (v1) acc <= sum;
    v2 <= ap_rst_n && v1 && last1;
  end

  // Stage 3: threshold into the output word.
  wire [PE*OUT_BITS-1:0] activations;
  sq_activate #(.PE(PE), .VALUE_BITS(ACC_BITS), .LEVELS(LEVELS), .T_BITS(T_BITS), .OUT_BITS(OUT_BITS),
                .OUT_OFFSET(OUT_OFFSET)) activate (.values(acc), .thresholds(t2), .activations(activations));
  sq_out_stage #(.WIDTH(PE*OUT_BITS), .LATENCY(2)) out_stage (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(fire && last), .has_space(has_space),
    .wr_data(activations), .wr_valid(v2), .out_tdata(out_tdata), .out_tvalid(out_tvalid), .out_tready(out_tready));
endmodule
`default_nettype wire
