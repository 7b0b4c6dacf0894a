// StreamingDataWidthConverter: IN_W-bit words to OUT_W-bit words of the same elements,
// between a producer's PE and its reader's SIMD. Steps over CHUNK = lcm(IN_W, OUT_W)
// bits: step t of max(READS, WRITES) reads word t while t < READS and writes word
// t - (STEPS - WRITES) once t >= STEPS - WRITES, from the chunk with this step's input
// already in it (as the HLS converter does: one step a clock). BUFFER: output words it
// may hold beyond its own two (a whole input vector of the MVAU it feeds).
`default_nettype none
module sq_width_converter #(
  parameter integer IN_W = 8,
  parameter integer OUT_W = 16,
  parameter integer CHUNK = 16,     // lcm(IN_W, OUT_W)
  parameter integer BUFFER = 0
) (
  input  wire             ap_clk,
  input  wire             ap_rst_n,
  input  wire [IN_W-1:0]  in_tdata,
  input  wire             in_tvalid,
  output wire             in_tready,
  output wire [OUT_W-1:0] out_tdata,
  output wire             out_tvalid,
  input  wire             out_tready,
  output wire             stall_in,
  output wire             stall_out
);
  localparam integer READS = CHUNK / IN_W, WRITES = CHUNK / OUT_W;
  localparam integer STEPS = READS > WRITES ? READS : WRITES;
  localparam integer TB = $clog2(STEPS + 1);
  localparam integer FIRST_WRITE_I = STEPS - WRITES, LAST_I = STEPS - 1;
  localparam [TB-1:0] READS_T = READS[TB-1:0];
  localparam [TB-1:0] FIRST_WRITE = FIRST_WRITE_I[TB-1:0];
  localparam [TB-1:0] LAST = LAST_I[TB-1:0];
  reg [CHUNK-1:0] buffer, merged;
  reg [TB-1:0] t;
  wire [31:0] t32 = {{(32-TB){1'b0}}, t};
  wire reading = t < READS_T;
  wire writing;
  generate
    if (FIRST_WRITE_I == 0) begin : g_always_writes
      assign writing = 1'b1;
    end else begin : g_writes_late
      assign writing = t >= FIRST_WRITE;
    end
  endgenerate
  wire has_space;
  wire fire = (!reading || in_tvalid) && (!writing || has_space);
  assign in_tready = fire && reading;
  assign stall_in = reading && !in_tvalid;
  assign stall_out = writing && !has_space && (!reading || in_tvalid);
  always @* begin
    merged = buffer;
    if (reading) merged[t32*IN_W +: IN_W] = in_tdata;
  end
  wire [OUT_W-1:0] word = merged[(t32 - FIRST_WRITE_I)*OUT_W +: OUT_W];
  always @(posedge ap_clk) begin
    if (!ap_rst_n) t <= {TB{1'b0}};
    else if (fire) t <= t == LAST ? {TB{1'b0}} : t + 1'b1;
    if (fire) buffer <= merged;
  end
  sq_out_stage #(.WIDTH(OUT_W), .LATENCY(0), .EXTRA(BUFFER)) out_stage (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(fire && writing), .has_space(has_space),
    .wr_data(word), .wr_valid(fire && writing), .out_tdata(out_tdata), .out_tvalid(out_tvalid), .out_tready(out_tready));
endmodule
`default_nettype wire
