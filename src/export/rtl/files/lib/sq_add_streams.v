// The residual add (FINN's AddStreams): out = a + b, PE elements a word.
`default_nettype none
module sq_add_streams #(
  parameter integer PE = 1,
  parameter integer A_BITS = 8,
  parameter integer A_SIGNED = 1,
  parameter integer B_BITS = 8,
  parameter integer B_SIGNED = 1,
  parameter integer OUT_BITS = 9
) (
  input  wire                   ap_clk,
  input  wire                   ap_rst_n,
  input  wire [PE*A_BITS-1:0]   a_tdata,
  input  wire                   a_tvalid,
  output wire                   a_tready,
  input  wire [PE*B_BITS-1:0]   b_tdata,
  input  wire                   b_tvalid,
  output wire                   b_tready,
  output wire [PE*OUT_BITS-1:0] out_tdata,
  output wire                   out_tvalid,
  input  wire                   out_tready,
  output wire                   stall_in,
  output wire                   stall_out
);
  localparam integer W = (A_BITS > B_BITS ? A_BITS : B_BITS) + 2;  // both operands, signed
  localparam integer BIG = W > OUT_BITS ? W : OUT_BITS;
  wire has_space;
  wire fire = a_tvalid && b_tvalid && has_space;
  assign a_tready = fire;
  assign b_tready = fire;
  assign stall_in = !(a_tvalid && b_tvalid);
  assign stall_out = a_tvalid && b_tvalid && !has_space;
  reg [PE*OUT_BITS-1:0] sum;
  reg [W-1:0] x, y, z;
  // verilator lint_off UNUSED
  reg [BIG+W-1:0] extended;
  // verilator lint_on UNUSED
  integer p;
  always @* begin
    for (p = 0; p < PE; p = p + 1) begin
      x = {{(W-A_BITS){A_SIGNED != 0 && a_tdata[p*A_BITS + A_BITS - 1]}}, a_tdata[p*A_BITS +: A_BITS]};
      y = {{(W-B_BITS){B_SIGNED != 0 && b_tdata[p*B_BITS + B_BITS - 1]}}, b_tdata[p*B_BITS +: B_BITS]};
      z = x + y;
      extended = {{BIG{z[W-1]}}, z};
      sum[p*OUT_BITS +: OUT_BITS] = extended[OUT_BITS-1:0];
    end
  end
  sq_out_stage #(.WIDTH(PE*OUT_BITS), .LATENCY(0)) out_stage (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(fire), .has_space(has_space),
    .wr_data(sum), .wr_valid(fire), .out_tdata(out_tdata), .out_tvalid(out_tvalid), .out_tready(out_tready));
endmodule
`default_nettype wire
