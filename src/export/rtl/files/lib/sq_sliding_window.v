// Sliding-window generator (FINN's ConvolutionInputGenerator) with the convolution's
// zero padding done in place. Input: the feature map row by row, pixel by pixel, C /
// SIMD words of SIMD channels. Output per output pixel:
//   standard (DEPTHWISE 0): for ky, kx: for each channel fold: a word  (the MVAU's order)
//   depthwise:              for each channel fold: for ky, kx: a word  (the VVAU's order)
// A line buffer of K + STRIDE rows (one memory, read one clock after the address):
// each clock the write side emits one window word (once the rows it needs are in, or a
// padding zero) and the read side takes one input word while the buffer has a free
// row, so reading the next rows overlaps writing the current windows. Frames follow
// each other without a gap: the read side may run one frame ahead (rows of the next
// frame into rows the current frame's last windows no longer need) or behind (rows no
// window reads), as FINN's free-running generator does. (The HLS generator, a call
// per frame, starts each frame from an empty buffer: where its input arrives slower
// than one word a clock, that gap is a measurable loss; rtlsim showed it.)
`default_nettype none
module sq_sliding_window #(
  parameter integer K = 3,
  parameter integer STRIDE = 1,
  parameter integer PAD = 1,
  parameter integer IFM_H = 8,
  parameter integer IFM_W = 8,
  parameter integer OFM_H = 8,
  parameter integer OFM_W = 8,
  parameter integer C = 8,
  parameter integer SIMD = 8,
  parameter integer BITS = 8,
  parameter integer DEPTHWISE = 0
) (
  input  wire                 ap_clk,
  input  wire                 ap_rst_n,
  input  wire [SIMD*BITS-1:0] in_tdata,
  input  wire                 in_tvalid,
  output wire                 in_tready,
  output wire [SIMD*BITS-1:0] out_tdata,
  output wire                 out_tvalid,
  input  wire                 out_tready,
  output wire                 stall_in,
  output wire                 stall_out
);
  localparam integer CF = C / SIMD;
  localparam integer ROWS = K + STRIDE;
  localparam integer WORDS = ROWS * IFM_W * CF;
  localparam integer READS = IFM_H * IFM_W * CF;
  localparam integer WRITES = OFM_H * OFM_W * K * K * CF;
  localparam integer W = SIMD * BITS;
  localparam integer CB = 16;  // row, column, kernel and fold counters
  localparam integer NB = $clog2((READS > WRITES ? READS : WRITES) + 1);  // word counts
  localparam integer AB = WORDS > 1 ? $clog2(WORDS) : 1;
  localparam integer BASE0 = (ROWS - PAD % ROWS) % ROWS;

  (* ram_style = "block" *) reg [W-1:0] buffer [0:WORDS-1];

  // Write side: output pixel (oy, ox), window position (ky, kx, cf); base: the buffer
  // slot of the window's first row.
  reg [CB-1:0] oy, ox, ky, kx, cf, base;
  reg [NB-1:0] wr, rd;
  // Read side: input row, column, channel fold, and the row's slot (cycling through the
  // buffer across frames); `ahead` / `behind`: the read side is in the next / the
  // previous frame of the write side's. slot0: the slot of the write frame's row 0.
  reg [CB-1:0] ry, rx, rcf, rslot, slot0;
  reg ahead, behind;
  wire signed [31:0] oy_i = {{(32-CB){1'b0}}, oy}, ox_i = {{(32-CB){1'b0}}, ox};
  wire signed [31:0] ky_i = {{(32-CB){1'b0}}, ky}, kx_i = {{(32-CB){1'b0}}, kx};
  wire signed [31:0] cf_i = {{(32-CB){1'b0}}, cf}, base_i = {{(32-CB){1'b0}}, base};
  wire signed [31:0] slot0_i = {{(32-CB){1'b0}}, slot0};
  wire signed [31:0] ry_i = {{(32-CB){1'b0}}, ry}, rx_i = {{(32-CB){1'b0}}, rx};
  wire signed [31:0] rcf_i = {{(32-CB){1'b0}}, rcf}, rslot_i = {{(32-CB){1'b0}}, rslot};
  wire signed [31:0] wr_i = {{(32-NB){1'b0}}, wr}, rd_i = {{(32-NB){1'b0}}, rd};

  wire signed [31:0] iy = oy_i * STRIDE + ky_i - PAD, ix = ox_i * STRIDE + kx_i - PAD;
  wire padding = iy < 0 || iy >= IFM_H || ix < 0 || ix >= IFM_W;
  wire signed [31:0] index = (iy * IFM_W + ix) * CF + cf_i;
  wire signed [31:0] slot = base_i + ky_i >= ROWS ? base_i + ky_i - ROWS : base_i + ky_i;
  // verilator lint_off UNUSED
  wire signed [31:0] read_address = (slot * IFM_W + ix) * CF + cf_i;  // below WORDS
  // verilator lint_on UNUSED
  wire writes_left = wr_i < WRITES;
  wire has_space;
  wire available = padding || ahead || (!behind && index < rd_i);
  wire w_fire = writes_left && available && has_space;
  assign stall_out = writes_left && available && !has_space;

  // The window position after this clock's word.
  reg [CB-1:0] n_ky, n_kx, n_cf, n_ox, n_oy, n_base;
  reg next_pixel;
  // verilator lint_off UNUSED
  reg signed [31:0] next_base;  // below ROWS
  // verilator lint_on UNUSED
  always @* begin
    n_ky = ky; n_kx = kx; n_cf = cf; n_ox = ox; n_oy = oy; n_base = base;
    next_pixel = 1'b0;
    next_base = base_i;
    if (w_fire) begin
      if (DEPTHWISE != 0) begin
        if (kx_i == K - 1) begin
          n_kx = {CB{1'b0}};
          if (ky_i == K - 1) begin
            n_ky = {CB{1'b0}};
            if (cf_i == CF - 1) begin n_cf = {CB{1'b0}}; next_pixel = 1'b1; end
            else n_cf = cf + 1'b1;
          end else n_ky = ky + 1'b1;
        end else n_kx = kx + 1'b1;
      end else begin
        if (cf_i == CF - 1) begin
          n_cf = {CB{1'b0}};
          if (kx_i == K - 1) begin
            n_kx = {CB{1'b0}};
            if (ky_i == K - 1) begin n_ky = {CB{1'b0}}; next_pixel = 1'b1; end
            else n_ky = ky + 1'b1;
          end else n_kx = kx + 1'b1;
        end else n_cf = cf + 1'b1;
      end
      if (next_pixel) begin
        if (ox_i == OFM_W - 1) begin
          n_ox = {CB{1'b0}};
          n_oy = oy + 1'b1;
          next_base = base_i + STRIDE >= ROWS ? base_i + STRIDE - ROWS : base_i + STRIDE;
          n_base = next_base[CB-1:0];
        end else n_ox = ox + 1'b1;
      end
    end
  end
  wire [NB-1:0] n_wr = w_fire ? wr + 1'b1 : wr;
  wire signed [31:0] n_wr_i = {{(32-NB){1'b0}}, n_wr};
  wire w_frame_done = n_wr_i == WRITES;

  // The lowest input row of the write frame a window still reads: rows below it are
  // free (rows of the next frame count from IFM_H). Read permission uses this clock's
  // registered state: at most a clock late, never early. One frame ahead at most.
  wire signed [31:0] first_row = oy_i * STRIDE - PAD;
  wire signed [31:0] lowest = first_row < 0 ? 0 : first_row;
  wire room = behind || (ahead ? ry_i + IFM_H < lowest + ROWS && rd_i < READS - 1 : ry_i < lowest + ROWS);
  wire r_fire = room && in_tvalid;
  assign in_tready = r_fire;
  assign stall_in = room && !in_tvalid;
  wire [NB-1:0] n_rd = r_fire ? rd + 1'b1 : rd;
  wire r_frame_done = {{(32-NB){1'b0}}, n_rd} == READS;
  // verilator lint_off UNUSED
  wire signed [31:0] write_address = (rslot_i * IFM_W + rx_i) * CF + rcf_i;
  // The next write frame's row-0 slot, and its first window's base (slot0 - PAD mod ROWS).
  wire signed [31:0] next_slot0 = (slot0_i + IFM_H) % ROWS;
  wire signed [31:0] next_base0 = (next_slot0 + ROWS - PAD % ROWS) % ROWS;
  // verilator lint_on UNUSED

  always @(posedge ap_clk)
    if (r_fire) buffer[write_address[AB-1:0]] <= in_tdata;
  reg [W-1:0] q;
  reg pad1, v1;
  always @(posedge ap_clk) begin
    q <= buffer[read_address[AB-1:0]];
    pad1 <= padding;
    v1 <= ap_rst_n && w_fire;
  end

  always @(posedge ap_clk) begin
    if (!ap_rst_n) begin
      oy <= {CB{1'b0}}; ox <= {CB{1'b0}}; ky <= {CB{1'b0}}; kx <= {CB{1'b0}}; cf <= {CB{1'b0}};
      base <= BASE0[CB-1:0];
      slot0 <= {CB{1'b0}};
      wr <= {NB{1'b0}}; rd <= {NB{1'b0}};
      ry <= {CB{1'b0}}; rx <= {CB{1'b0}}; rcf <= {CB{1'b0}}; rslot <= {CB{1'b0}};
      ahead <= 1'b0; behind <= 1'b0;
    end else begin
      if (w_frame_done) begin  // the write side starts the next frame
        oy <= {CB{1'b0}}; ox <= {CB{1'b0}}; ky <= {CB{1'b0}}; kx <= {CB{1'b0}}; cf <= {CB{1'b0}};
        wr <= {NB{1'b0}};
        slot0 <= next_slot0[CB-1:0];
        base <= next_base0[CB-1:0];
      end else begin
        oy <= n_oy; ox <= n_ox; ky <= n_ky; kx <= n_kx; cf <= n_cf; base <= n_base;
        wr <= n_wr;
      end
      // ahead / behind: the read frame less the write frame (+1, 0, -1).
      if (w_frame_done && !r_frame_done) begin
        if (ahead) ahead <= 1'b0; else behind <= 1'b1;
      end else if (r_frame_done && !w_frame_done) begin
        if (behind) behind <= 1'b0; else ahead <= 1'b1;
      end
      if (r_frame_done) begin
        rd <= {NB{1'b0}}; ry <= {CB{1'b0}}; rx <= {CB{1'b0}}; rcf <= {CB{1'b0}};
        rslot <= rslot_i == ROWS - 1 ? {CB{1'b0}} : rslot + 1'b1;
      end else begin
        rd <= n_rd;
        if (r_fire) begin
          if (rcf_i == CF - 1) begin
            rcf <= {CB{1'b0}};
            if (rx_i == IFM_W - 1) begin
              rx <= {CB{1'b0}};
              ry <= ry + 1'b1;
              rslot <= rslot_i == ROWS - 1 ? {CB{1'b0}} : rslot + 1'b1;
            end else rx <= rx + 1'b1;
          end else rcf <= rcf + 1'b1;
        end
      end
    end
  end

  sq_out_stage #(.WIDTH(W), .LATENCY(1)) out_stage (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(w_fire), .has_space(has_space),
    .wr_data(pad1 ? {W{1'b0}} : q), .wr_valid(v1), .out_tdata(out_tdata), .out_tvalid(out_tvalid),
    .out_tready(out_tready));
endmodule
`default_nettype wire
